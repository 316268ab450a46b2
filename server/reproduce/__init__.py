"""``pa10-servo reproduce``: the paper's experiment as measured claims.

The experiment: docs/METHOD.md §The experiment.

Modules: :mod:`~server.reproduce.experiment` (which runs, and running them),
:mod:`~server.reproduce.metrics` (numbers of one run), :mod:`~server.reproduce.claims`
(the paper's claims with thresholds and verdicts), :mod:`~server.reproduce.report`
(``report.md`` / ``report.json``), :mod:`~server.reproduce.figures` (PNG figures),
:mod:`~server.reproduce.pipeline` (all of it, for the CLI).
"""

from server.reproduce.pipeline import ReproduceResult, reproduce

__all__ = ["ReproduceResult", "reproduce"]
