"""The floor of the pipeline: its errors, the typed records a dataset adapter yields, and geometry.

Everything else in the pipeline imports these; they import nothing of the pipeline but each other.
"""
