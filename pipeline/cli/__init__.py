"""The pipeline's command-line commands (thin click commands over the library): `run.py` (run, scans),
`tools.py` (inspect, validate), `vfm.py` (export-vfm), listed by `commands.py`. The `superflow-pipeline`
group that holds them, with the synthetic world's commands, is `superflow.cli`."""
