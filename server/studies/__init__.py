"""Studies: sweeps of run parameters, run on all cores (the worker pool) or on Ray.

- :mod:`server.studies.spec`: the spec (pydantic) and its expansion into validated runs;
- :mod:`server.studies.table`: one row per run (swept values, then summary metrics);
- :mod:`server.studies.plots`: heat maps and line plots of a metric over swept fields;
- :mod:`server.studies.service`: the study service (local backend through the run
  manager, Ray backend through :mod:`server.studies.ray_backend`), status and resume.
"""
