"""Benchmarks that call the ML core in-process: `c4l bench paper` reproduces the paper's tables on DriveSynth.

Part of the core package but not of the ML core: it may import anything in `c4l.ml`, and never the services,
fastapi, celery or sqlalchemy (the benchmark measures the method, not the deployment).
"""
