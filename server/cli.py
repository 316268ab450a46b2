"""Command line: ``pa10-servo run | reproduce | serve``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from pydantic import ValidationError


def _format_validation(exc: ValidationError) -> str:
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "config"
        lines.append(f"  {loc}: {err['msg']}")
    return "invalid configuration:\n" + "\n".join(lines)


def build_config(preset_name: str, sets: list[str]) -> Any:
    """A validated RunConfig from a preset and ``key=value`` overrides."""
    from server.sim.config import parse_set_option, preset

    overrides: dict[str, object] = {}
    for text in sets:
        key, value = parse_set_option(text)
        overrides[key] = value
    return preset(preset_name, overrides)


def cmd_run(args: argparse.Namespace) -> int:
    """Run one configuration headless, with a progress bar; write CSV + JSON."""
    from tqdm import tqdm

    from server.export import write_run_files
    from server.sim.run import ServoRun

    try:
        config = build_config(args.preset, args.set or [])
    except ValidationError as exc:
        print(_format_validation(exc), file=sys.stderr)
        return 2
    except (KeyError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    bar = tqdm(total=config.n_cycles, unit="cycle", disable=args.quiet, file=sys.stderr)

    def progress(k: int, n: int) -> None:
        bar.update(k - bar.n)

    run = ServoRun(config, progress=progress, image_every=0)
    result = run.execute()
    bar.close()
    meta = {
        "preset": args.preset,
        "config": config.model_dump(mode="json"),
        "status": result.status,
        "reason": result.reason,
        "events": [e.__dict__ for e in result.events],
        "summary": result.summary,
    }
    if args.out:
        sidecar = write_run_files(Path(args.out), result.columns, result.rows, meta)
        print(f"wrote {args.out} and {sidecar}", file=sys.stderr)
    print(json.dumps({"status": result.status, "reason": result.reason, **result.summary}))
    return 0 if result.status == "finished" else 1


def make_parser() -> argparse.ArgumentParser:
    """The argument parser of all subcommands."""
    parser = argparse.ArgumentParser(
        prog="pa10-servo", description="Adaptive visual servoing with kinematic redundancy"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one configuration headless")
    run.add_argument("--preset", default="case3", help="case1 | case2 | case3 (default case3)")
    run.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help='override a config field; VALUE is JSON, e.g. --set gain=0.1 --set alpha="[0,0,1]"',
    )
    run.add_argument("--out", metavar="FILE.csv", help="write the samples CSV and a JSON sidecar")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=cmd_run)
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
