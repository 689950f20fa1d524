"""The pipeline's stages, one module each, each a pure function at its heart.

The order and the wiring (declared inputs and outputs) live in one place: `superflow.pipeline.run.graph`.
"""
