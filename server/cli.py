"""Command line: ``pa10-servo run | reproduce | serve | study``."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from core import method_names


def _format_validation(exc: ValidationError) -> str:
    from server.validation import error_lines

    return "invalid configuration:\n" + "\n".join(f"  {line}" for line in error_lines(exc))


def build_config(preset_name: str, sets: list[str]) -> Any:
    """A validated RunConfig from a preset and ``key=value`` overrides."""
    from server.sim.config import parse_set_option, preset

    overrides: dict[str, object] = {}
    for text in sets:
        key, value = parse_set_option(text)
        overrides[key] = value
    return preset(preset_name, overrides)


def _refused(problem: str | None) -> bool:
    """Print ``problem`` (a folder a command cannot write) as an error; True if there is one."""
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
    return problem is not None


def cmd_run(args: argparse.Namespace) -> int:
    """Run one configuration headless, with a progress bar; write CSV + JSON."""
    from server.datadir import output_dir_problem

    try:
        config = build_config(args.preset, args.set or [])
    except ValidationError as exc:
        print(_format_validation(exc), file=sys.stderr)
        return 2
    except KeyError as exc:  # str(KeyError) is the repr of its message: print the message
        print(f"error: {exc.args[0] if exc.args else exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.out and _refused(output_dir_problem(Path(args.out).parent, "write the run into")):
        return 2  # before the run, not after it

    from tqdm import tqdm

    from server.export import run_meta, write_run_files
    from server.sim.run import ServoRun
    from server.sim.types import RunStatus

    bar = tqdm(total=config.n_cycles, unit="cycle", disable=args.quiet, file=sys.stderr)

    def progress(k: int, n: int) -> None:
        bar.update(k - bar.n)

    run = ServoRun(config, progress=progress, image_every=0)
    result = run.execute()
    bar.close()
    meta = run_meta(
        preset=args.preset,
        config=config,
        status=result.status,
        reason=result.reason,
        summary=result.summary,
        events=result.events,
    )
    if args.out:
        sidecar = write_run_files(Path(args.out), result.columns, result.rows, meta)
        print(f"wrote {args.out} and {sidecar}", file=sys.stderr)
    line = {"status": meta["status"], "reason": result.reason, **meta["summary"]}
    print(json.dumps(line, allow_nan=False))
    return 0 if result.status is RunStatus.FINISHED else 1


def cmd_serve(args: argparse.Namespace) -> int:
    """Serve the REST API (and the live view, if present) under uvicorn until interrupted."""
    import uvicorn

    from server.app import create_app
    from server.datadir import data_dir_problem
    from server.ports import port_problem
    from server.settings import Settings
    from server.view import create_live_view

    given = {
        "host": args.host,
        "port": args.port,
        "data_dir": args.data,
        "view_host": args.viser_host,
        "view_port": args.viser_port,
    }
    overrides: dict[str, Any] = {k: v for k, v in given.items() if v is not None}
    if args.allow_remote_without_token:
        overrides["allow_remote_without_token"] = True
    if args.no_view:
        overrides["view_enabled"] = False
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        print(_format_validation(exc).replace("configuration", "settings"), file=sys.stderr)
        return 2
    problem = settings.bind_problem() or data_dir_problem(settings.data_dir)
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    factory = create_live_view if settings.view_enabled else None
    ports = [("REST API", settings.host, settings.port)]
    if factory is not None:
        ports.append(("live view", settings.view_host, settings.view_port))
    for what, host, port in ports:
        taken = port_problem(host, port)
        if taken is not None:
            flag = "--viser-port / PA10_SERVO_VIEW_PORT" if what == "live view" else "--port"
            print(
                f"error: the {what} port {host}:{port} is not free ({taken}); "
                f"choose another with {flag} (make serve PORT=… VIEW_PORT=…)",
                file=sys.stderr,
            )
            return 2
    app = create_app(settings, view_factory=factory)
    view = f", live view on http://{settings.view_host}:{settings.view_port}/" if factory else ""
    print(
        f"pa10-servo: dashboard on http://{settings.host}:{settings.port}/ "
        f"(REST API under /api{view}); runs stored in {settings.db_path}",
        file=sys.stderr,
    )
    from server.api.guard import guarded_h11

    uvicorn.run(
        app,
        host=settings.host,
        port=settings.port,
        log_level=args.log_level,
        http=guarded_h11(settings.header_timeout_s),  # a whole request within the timeout
        timeout_keep_alive=5,  # idle keep-alive connections close after 5 s
        h11_max_incomplete_event_size=16 * 1024,  # request line + headers [bytes]
        limit_concurrency=settings.max_connections,  # beyond: 503, no unbounded fds
    )
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Run the paper's experiment; write runs, figures and the report; print the claims."""
    from server.datadir import output_dir_problem

    out = Path(args.out)
    if _refused(output_dir_problem(out, "write the reproduction into")):
        return 2
    from server.reproduce import reproduce

    result = reproduce(
        out,
        feature_source=args.feature_source,
        quick=args.quick,
        workers=args.workers,
        quiet=args.quiet,
        methods=not args.no_methods,
        arm7=not args.no_arm7,
    )
    for c in result.claims:
        print(f"{c.verdict}  {c.id}: {c.measured}  [{c.threshold}]")
    n_pass = sum(c.passed for c in result.claims)
    print(f"{n_pass}/{len(result.claims)} claims hold; see {out / 'report.md'}", file=sys.stderr)
    return 0 if result.all_passed else 1


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


STUDY_DB = "study.sqlite3"
"""The store a study's runs are kept in, in its --out folder (the CLI's own)."""


class _StudyRefusedError(Exception):
    """A study that cannot start or resume (exit code 2); the message says why."""


def cmd_study(args: argparse.Namespace) -> int:
    """Run a study (a sweep of run parameters) with a progress bar; write its files.

    ``study resume [ID] --out DIR`` runs what an interrupted (or cancelled) study left.
    """
    if args.spec == "resume":
        return _resume_study(args)
    if args.study_id is not None or args.retry_failed:
        extra = repr(args.study_id) if args.study_id is not None else "--retry-failed"
        print(f"error: {extra} goes with study resume only", file=sys.stderr)
        return 2
    from server.datadir import output_dir_problem
    from server.studies.files import safe_name
    from server.studies.service import ray_available
    from server.studies.spec import StudySpec

    try:
        raw = json.loads(Path(args.spec).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        print(f"error: cannot read the study spec {args.spec}: {exc}", file=sys.stderr)
        return 2
    backend = args.backend or (raw.pop("backend", None) if isinstance(raw, dict) else None)
    if isinstance(raw, dict):
        raw.pop("backend", None)
    backend = backend or "local"
    if backend not in ("local", "ray"):
        print(f"error: backend must be local or ray, got {backend!r}", file=sys.stderr)
        return 2
    try:
        spec = StudySpec.model_validate(raw)
    except ValidationError as exc:
        print(_format_validation(exc).replace("configuration", "study spec"), file=sys.stderr)
        return 2
    if backend == "ray" and not ray_available():
        print("error: --backend ray needs Ray: pip install 'pa10-servo[cluster]'", file=sys.stderr)
        return 2
    workers = _study_workers(args)
    if workers is None or not _study_is_valid(spec):
        return 2
    out = Path(args.out or f"study-{safe_name(spec.name)}")
    if _refused(output_dir_problem(out, "write the study's files into", STUDY_DB)):
        return 2
    return _execute_study(args, out, workers, lambda service: service.create(spec, backend))


def _resume_study(args: argparse.Namespace) -> int:
    """``study resume [ID] --out DIR``: the runs an ended study has not finished."""
    from server.datadir import output_dir_problem
    from server.studies.service import StudyNotFound, StudyService
    from server.studies.spec import StudyInvalid

    if not args.out:
        print("error: study resume needs --out DIR, the study's folder", file=sys.stderr)
        return 2
    out = Path(args.out)
    if not (out / STUDY_DB).is_file():
        print(
            f"error: no study to resume in {out}: {out / STUDY_DB} does not exist (it is "
            "written by pa10-servo study SPEC.json --out DIR)",
            file=sys.stderr,
        )
        return 2
    workers = _study_workers(args)
    if workers is None or _refused(output_dir_problem(out, "resume the study in", STUDY_DB)):
        return 2

    def resume(service: StudyService) -> tuple[str, int]:
        study_id = args.study_id or _only_study(service, out)
        try:
            record = service.get(study_id)
            if args.backend and args.backend != record.backend:
                raise _StudyRefusedError(
                    f"study {study_id} runs on its own backend ({record.backend}), "
                    f"not --backend {args.backend}"
                )
            n = service.resume(study_id, retry_failed=args.retry_failed)
        except StudyNotFound:
            raise _StudyRefusedError(f"no study {study_id} in {out / STUDY_DB}") from None
        except StudyInvalid as exc:
            issues = "; ".join(str(i["msg"]) for i in exc.issues)
            raise _StudyRefusedError(f"study {study_id} cannot resume: {issues}") from None
        return study_id, n

    return _execute_study(args, out, workers, resume)


def _only_study(service: Any, out: Path) -> str:
    """The id of the one study in the folder's store (resume without an ID)."""
    studies = service.store.list_studies(limit=2)
    if len(studies) != 1:
        found = "none" if not studies else "several: give its ID"
        raise _StudyRefusedError(f"{out / STUDY_DB} holds {found}")
    study_id: str = studies[0].id
    return study_id


def _study_workers(args: argparse.Namespace) -> int | None:
    """The runs at the same time (--workers, default the cores); None (said why) if < 1."""
    workers: int = args.workers or _cores()
    if workers < 1:
        print("error: --workers must be at least 1", file=sys.stderr)
        return None
    return workers


def _study_is_valid(spec: Any) -> bool:
    """Validate every run of the spec before anything is written; print what is wrong."""
    from server.studies.spec import StudyInvalid, StudyLimits, expand

    try:
        expand(spec, StudyLimits(max_duration_s=3600.0))
    except StudyInvalid as exc:
        print("invalid study:", file=sys.stderr)
        for issue in exc.issues:
            loc = ".".join(str(p) for p in issue["loc"]) or "spec"
            print(f"  {loc}: {issue['msg']}", file=sys.stderr)
        return False
    return True


def _execute_study(
    args: argparse.Namespace,
    out: Path,
    workers: int,
    begin: Callable[[Any], tuple[str, int]],
) -> int:
    """Start the study (``begin(service)`` creates or resumes it: its id and the runs it
    starts), show its progress until it ends (Ctrl-C cancels it), write its files, print
    its line."""
    import time

    from tqdm import tqdm

    from server.manager import RunManager
    from server.store import RunStore
    from server.studies.files import write_study_files
    from server.studies.service import StudyService
    from server.studies.spec import StudyLimits

    store = RunStore(out / STUDY_DB)
    manager = RunManager(
        store, max_parallel=workers, max_queue=2 * workers, image_every=0, flush_every_s=1.0
    )
    service = StudyService(
        store,
        manager,
        limits=StudyLimits(max_duration_s=3600.0),
        ray_address=args.ray_address,
        ray_cpus=workers,
    )
    try:
        manager.start()
        service.start()
        try:
            study_id, n_runs = begin(service)
        except _StudyRefusedError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        record = service.get(study_id)
        p = service.progress(study_id)
        runs = f"{n_runs} runs" if n_runs == record.n_runs else f"{n_runs} of {record.n_runs} runs"
        where = f"Ray ({args.ray_address or 'RAY_ADDRESS or a local instance'})"
        print(
            f"study {record.name} ({study_id}): {runs} on "
            f"{where if record.backend == 'ray' else f'{workers} worker(s)'}; files in {out}",
            file=sys.stderr,
        )
        bar = tqdm(
            total=record.n_runs, initial=p["done"], unit="run", disable=args.quiet, file=sys.stderr
        )
        try:
            while service.is_active(study_id):
                p = service.progress(study_id)
                bar.update(p["done"] - bar.n)
                bar.set_postfix(failed=p["failed"], running=p["running"], refresh=False)
                time.sleep(0.5)
        except KeyboardInterrupt:
            print(
                f"cancelling the study … (resume it: pa10-servo study resume {study_id} "
                f"--out {out})",
                file=sys.stderr,
            )
            service.cancel(study_id)
        p = service.progress(study_id)
        bar.update(p["done"] - bar.n)
        bar.set_postfix(failed=p["failed"], running=0)
        bar.close()
        doc = write_study_files(service, study_id, out)
    finally:
        service.shutdown()
        manager.shutdown()
        store.close()
    for problem in doc["figure_problems"]:
        print(f"warning: {problem}", file=sys.stderr)
    line = {
        "study_id": study_id,
        "status": doc["status"],
        "reason": doc["reason"],
        "n_runs": doc["n_runs"],
        "finished": doc["progress"]["finished"],
        "failed": doc["progress"]["failed"],
        "wall_time_s": doc["progress"]["elapsed_s"],
        "out": str(out),
    }
    print(json.dumps(line, allow_nan=False))
    return 0 if doc["status"] == "finished" else 1


def _add_study_parser(sub: Any) -> None:
    """The ``study`` subcommand's arguments."""
    st = sub.add_parser(
        "study",
        help="run a study: a sweep of run parameters (examples/studies/)",
        description="Expand SPEC.json into runs (grid, runs, random, repeats), validate them "
        "all, run them on all cores (--backend local) or as Ray tasks (--backend ray), and "
        "write table.csv/.json, the figures and each run's CSV + JSON into --out. "
        "'study resume [ID] --out DIR' runs what an interrupted or cancelled study in DIR "
        "left (the points without a finished or failed run) and writes its files again.",
    )
    st.add_argument(
        "spec",
        metavar="SPEC.json | resume",
        help="the study spec (README.md, Studies), or resume",
    )
    st.add_argument(
        "study_id",
        nargs="?",
        metavar="ID",
        help="with resume: the study's id (default: the only study in --out)",
    )
    st.add_argument(
        "--backend",
        choices=["local", "ray"],
        help="local: worker processes on this machine (default); ray: Ray tasks",
    )
    st.add_argument(
        "--workers",
        type=int,
        help="runs at the same time (default: the number of cores); with ray and no "
        "cluster: the local Ray instance's CPUs",
    )
    st.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="Ray cluster to use (default: RAY_ADDRESS, else a local Ray instance)",
    )
    st.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (default: study-<name> in this folder); with resume: the "
        "study's folder (required)",
    )
    st.add_argument(
        "--retry-failed",
        action="store_true",
        help="with resume: run the points whose run failed again too",
    )
    st.add_argument("--quiet", action="store_true", help="no progress bar")
    st.set_defaults(func=cmd_study)


def _add_reproduce_parser(sub: Any) -> None:
    """The ``reproduce`` subcommand's arguments."""
    rep = sub.add_parser("reproduce", help="reproduce the paper's experiment (docs/METHOD.md)")
    rep.add_argument("--out", default="results", metavar="DIR", help="output folder (results/)")
    rep.add_argument(
        "--feature-source",
        default="vision",
        choices=["vision", "projection"],
        help="rendered image + tracker (default) or exact projection",
    )
    rep.add_argument("--quick", action="store_true", help="short schedule (a few seconds)")
    rep.add_argument("--workers", type=int, default=1, help="runs at the same time (default 1)")
    rep.add_argument("--quiet", action="store_true", help="no progress bars")
    rep.add_argument(
        "--no-methods",
        action="store_true",
        help="skip the methods section (every control method on CASE 3's schedule, a sine "
        "target with and without feed-forward; docs/METHOD.md §Baselines)",
    )
    rep.add_argument(
        "--no-arm7",
        action="store_true",
        help="skip the seven-joint section (arm7_point, arm7_pose, arm7_limits and a "
        "Φ3-only control)",
    )
    rep.set_defaults(func=cmd_reproduce)


def make_parser() -> argparse.ArgumentParser:
    """The argument parser of all subcommands."""
    parser = argparse.ArgumentParser(
        prog="pa10-servo", description="Adaptive visual servoing with kinematic redundancy"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one configuration headless")
    run.add_argument(
        "--preset",
        default="case3",
        help="a built-in preset: case1 | case2 | case3 (the paper's) | arm7_point | arm7_pose"
        " | arm7_limits (all seven joints); default case3",
    )
    run.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help='override a config field; VALUE is JSON, e.g. --set gain=0.1 --set alpha="[0,0,1]"; '
        "the control method: --set method=NAME, NAME one of " + ", ".join(method_names()),
    )
    run.add_argument("--out", metavar="FILE.csv", help="write the samples CSV and a JSON sidecar")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=cmd_run)
    serve = sub.add_parser("serve", help="serve the REST API (and the live view)")
    serve.add_argument("--host", help="address to bind (default 127.0.0.1; env PA10_SERVO_HOST)")
    serve.add_argument("--port", type=int, help="TCP port (default 8000; env PA10_SERVO_PORT)")
    serve.add_argument(
        "--data", metavar="DIR", help="data directory (default ./data; env PA10_SERVO_DATA)"
    )
    serve.add_argument(
        "--allow-remote-without-token",
        action="store_true",
        help="allow a non-loopback --host without PA10_SERVO_TOKEN (unsafe)",
    )
    serve.add_argument(
        "--viser-host",
        help="address of the live view (default 127.0.0.1; env PA10_SERVO_VIEW_HOST); a "
        "non-loopback one needs PA10_SERVO_TOKEN (its controls are then locked per browser)",
    )
    serve.add_argument(
        "--viser-port",
        type=int,
        help="port of the live view (default 8080; env PA10_SERVO_VIEW_PORT)",
    )
    serve.add_argument("--no-view", action="store_true", help="do not start the live view")
    serve.add_argument(
        "--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"]
    )
    serve.set_defaults(func=cmd_serve)
    _add_reproduce_parser(sub)
    _add_study_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pa10-servo`` console script."""
    args = make_parser().parse_args(argv)
    code: int = args.func(args)
    return code


def console() -> None:
    """Console-script wrapper: exit with ``main``'s code."""
    sys.exit(main())


if __name__ == "__main__":
    console()
