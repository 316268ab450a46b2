"""Study specs: a base run and the runs to make from it, validated and expanded up front.

A study is ``base`` (a preset and overrides, as for one run) plus the points to run:

- ``grid``: field → list of values; the Cartesian product of the lists;
- ``runs``: an explicit list of overrides, one point each;
- ``random``: ``count`` samples of field → range (or choices), drawn with ``seed``.

Given together, the parts multiply: every ``runs`` entry × every grid point × every random
sample (an absent part counts as one empty point), so ``runs`` can name the cases and
``grid`` sweep a parameter within each. A field may be swept by one part only. Each point
runs ``repeats`` times; repeat r uses seed = (the point's seed) + r, so repeats differ
in their pixel noise and the same spec always gives the same seeds.

Fields are RunConfig's, by dotted path: ``gain``, ``target.schedule.amplitude_px``,
``joint_ranges_deg.w1``; an integer segment indexes a list (``alpha.1`` is α2,
``J0.0.1`` is Ĵ(0)'s row 1, column 2). Every expanded config is validated with
:class:`RunConfig` before anything runs (:func:`expand`); an invalid one is refused with
the field and the point's values named (:class:`StudyInvalid`).
"""

from __future__ import annotations

import copy
import itertools
import math
import re
import types
import typing
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StrictInt,
    ValidationError,
    field_validator,
    model_validator,
)

from server.sim.config import PRESETS, RunConfig
from server.validation import excerpt, named_field

__all__ = [
    "MAX_STUDY_RUNS",
    "FigureSpec",
    "RandomChoices",
    "RandomRange",
    "RandomSpec",
    "StudyBase",
    "StudyInvalid",
    "StudyLimits",
    "StudyPoint",
    "StudySpec",
    "apply_path",
    "expand",
    "path_unit",
]

MAX_STUDY_RUNS = 10_000
"""Most runs one study may expand to [-] (repeats included)."""

MAX_ISSUES = 10
"""Most problems one refusal lists (the first ones found)."""

_PATH = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.([A-Za-z_][A-Za-z0-9_]*|[0-9]+))*")


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


def _check_path(path: str) -> str:
    if not _PATH.fullmatch(path):
        raise ValueError(
            f"{excerpt(path, 64)!r} is not a field path: use RunConfig field names joined by "
            "'.', with integers for list positions (e.g. 'gain', 'alpha.1', "
            "'target.schedule.amplitude_px')"
        )
    head = path.split(".", 1)[0]
    if head not in RunConfig.model_fields:
        raise ValueError(f"unknown field {head!r}: not a RunConfig field (GET /api/presets)")
    return path


class StudyBase(_In):
    """The run every point starts from: a preset and overrides, as for one run."""

    preset: str = Field(
        min_length=1,
        max_length=64,
        description=f"Preset to start from: {' | '.join(PRESETS)}, or a saved one "
        "(GET /api/presets)",
    )
    overrides: dict[str, Any] = Field(
        default_factory=dict,
        description="RunConfig fields replacing the preset's (dotted paths allowed), with "
        "RunConfig's units (e.g. duration_s [s], gain [-])",
    )

    @field_validator("overrides")
    @classmethod
    def _paths(cls, overrides: dict[str, Any]) -> dict[str, Any]:
        for path in overrides:
            _check_path(path)
        return overrides


class RandomRange(_In):
    """Uniform samples in [low, high] (in log10 with ``scale`` 'log')."""

    low: float = Field(description="Lowest value, in the field's unit")
    high: float = Field(description="Highest value, in the field's unit")
    scale: Literal["linear", "log"] = Field(
        default="linear", description="'log': uniform in log10 (low and high > 0)"
    )
    integer: StrictBool = Field(default=False, description="Round each sample to an integer")

    @model_validator(mode="after")
    def _ordered(self) -> RandomRange:
        if not self.low <= self.high:
            raise ValueError(f"high: must be ≥ low ({self.high} < {self.low})")
        if self.scale == "log" and self.low <= 0:
            raise ValueError(f"low: must be > 0 with scale 'log', got {self.low}")
        return self


class RandomChoices(_In):
    """One of ``choices`` per sample, each equally likely."""

    choices: list[Any] = Field(min_length=1, max_length=MAX_STUDY_RUNS, description="Values")


def _range_from_pair(value: Any) -> Any:
    """``[low, high]`` is short for ``{"low": low, "high": high}``."""
    if isinstance(value, list | tuple) and len(value) == 2:
        return {"low": value[0], "high": value[1]}
    return value


RandomField = Annotated[RandomRange | RandomChoices, Field(union_mode="left_to_right")]


class RandomSpec(_In):
    """``count`` random points, each field drawn independently with ``seed``."""

    fields: dict[str, RandomField] = Field(
        min_length=1,
        description="Field path → [low, high], {low, high, scale, integer} or {choices}",
    )
    count: StrictInt = Field(ge=1, le=MAX_STUDY_RUNS, description="Points to draw [-]")
    seed: StrictInt = Field(default=0, ge=0, description="Seed of the draws [-]")

    @field_validator("fields", mode="before")
    @classmethod
    def _pairs(cls, fields: Any) -> Any:
        if isinstance(fields, Mapping):
            return {k: _range_from_pair(v) for k, v in fields.items()}
        return fields

    @field_validator("fields")
    @classmethod
    def _paths(cls, fields: dict[str, Any]) -> dict[str, Any]:
        for path in fields:
            _check_path(path)
        return fields

    def draw(self) -> list[dict[str, Any]]:
        """The ``count`` points, the same for the same spec (numpy's PCG64 with ``seed``)."""
        rng = np.random.default_rng(self.seed)
        columns: dict[str, list[Any]] = {}
        for path, dist in self.fields.items():
            if isinstance(dist, RandomChoices):
                picks = rng.integers(0, len(dist.choices), self.count)
                columns[path] = [copy.deepcopy(dist.choices[int(i)]) for i in picks]
                continue
            if dist.scale == "log":
                lo, hi = math.log10(dist.low), math.log10(dist.high)
                values = 10.0 ** rng.uniform(lo, hi, self.count)
            else:
                values = rng.uniform(dist.low, dist.high, self.count)
            columns[path] = [round(float(v)) if dist.integer else float(v) for v in values]
        return [{p: columns[p][i] for p in self.fields} for i in range(self.count)]


class FigureSpec(_In):
    """A figure the CLI writes with the table (the REST API draws any on request)."""

    name: Literal["heatmap", "lines"] = Field(
        description="'heatmap': metric over x × y; 'lines': metric over x, one line per y"
    )
    metric: str = Field(
        default="final_error_px",
        max_length=100,
        description="A table metric, e.g. joint_ranges.w1.max_excursion_deg",
    )
    x: str | None = Field(default=None, description="Swept field on x (default: the first)")
    y: str | None = Field(default=None, description="Second swept field (heat map: on y)")
    agg: Literal["mean", "median", "min", "max"] = Field(
        default="mean", description="How runs sharing a cell combine"
    )


class StudySpec(_In):
    """A study: a base run and the runs to make from it (see the module docs)."""

    model_config = ConfigDict(
        extra="forbid",
        allow_inf_nan=False,
        json_schema_extra={
            "examples": [
                {
                    "name": "alpha2-x-gain",
                    "base": {
                        "preset": "case3",
                        "overrides": {"feature_source": "projection", "duration_s": 10},
                    },
                    "grid": {
                        "alpha": [[0, 2e-6, 1], [0, 2e-5, 1], [0, 2e-4, 1]],
                        "gain": [0.03, 0.05, 0.1],
                    },
                    "repeats": 1,
                }
            ]
        },
    )

    name: str = Field(min_length=1, max_length=100, description="Name of the study")
    description: str = Field(default="", max_length=2000, description="What it asks, in words")
    base: StudyBase = Field(description="The run every point starts from")
    grid: dict[str, list[Any]] = Field(
        default_factory=dict,
        description="Field path → values (RunConfig units); the Cartesian product",
    )
    runs: list[dict[str, Any]] = Field(
        default_factory=list,
        max_length=MAX_STUDY_RUNS,
        description="Explicit points: field path → value each (RunConfig units)",
    )
    random: RandomSpec | None = Field(default=None, description="Random points")
    repeats: StrictInt = Field(
        default=1, ge=1, le=MAX_STUDY_RUNS, description="Runs per point, seeds seed + 0 … [-]"
    )
    figures: list[FigureSpec] = Field(
        default_factory=list,
        max_length=20,
        description="Figures `pa10-servo study` writes (default: a heat map over the first "
        "two swept fields and lines over the first)",
    )

    @field_validator("grid")
    @classmethod
    def _grid(cls, grid: dict[str, list[Any]]) -> dict[str, list[Any]]:
        for path, values in grid.items():
            _check_path(path)
            if not values:
                raise ValueError(f"{path}: give at least one value")
            if len(values) > MAX_STUDY_RUNS:
                raise ValueError(f"{path}: more than {MAX_STUDY_RUNS} values")
        return grid

    @field_validator("runs")
    @classmethod
    def _runs(cls, runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
        for point in runs:
            for path in point:
                _check_path(path)
        return runs

    @model_validator(mode="after")
    def _one_part_per_field(self) -> StudySpec:
        owners: dict[str, str] = {}
        parts: list[tuple[str, Sequence[str]]] = [("grid", list(self.grid))]
        parts.append(("runs", list(dict.fromkeys(p for run in self.runs for p in run))))
        if self.random is not None:
            parts.append(("random", list(self.random.fields)))
        for part, paths in parts:
            for path in paths:
                for other, owner in owners.items():
                    if _overlap(path, other) and (owner != part or path != other):
                        raise ValueError(
                            f"{part}: {path!r} is swept by {owner} too ({other!r}): "
                            "sweep each field in one part only"
                        )
                owners[path] = part
        return self

    def swept(self) -> list[str]:
        """The swept field paths, in order: runs, grid, random."""
        paths = list(dict.fromkeys(p for run in self.runs for p in run))
        paths += list(self.grid)
        if self.random is not None:
            paths += list(self.random.fields)
        return paths

    def count(self) -> int:
        """How many runs the spec expands to (computed without expanding)."""
        n = max(1, len(self.runs)) * math.prod(len(v) for v in self.grid.values())
        if self.random is not None:
            n *= self.random.count
        return n * self.repeats

    def points(self) -> Iterator[dict[str, Any]]:
        """The points' swept values (path → value), without repeats, in run order."""
        runs = self.runs or [{}]
        keys = list(self.grid)
        combos = itertools.product(*self.grid.values())
        grid = [dict(zip(keys, combo, strict=True)) for combo in combos]
        drawn = self.random.draw() if self.random is not None else [{}]
        for run in runs:
            for g in grid:
                for r in drawn:
                    yield {**run, **g, **r}


def _overlap(a: str, b: str) -> bool:
    """Whether one path is the other or inside it (``target`` and ``target.schedule``)."""
    return a == b or a.startswith(b + ".") or b.startswith(a + ".")


@dataclass(frozen=True)
class StudyLimits:
    """The server's limits a study must fit (the CLI has none but the run count)."""

    max_runs: int = MAX_STUDY_RUNS  #: runs per study [-]
    max_duration_s: float | None = None  #: longest run [s]
    max_samples: int | None = None  #: control cycles per run [-]
    max_study_samples: int | None = None  #: control cycles of the whole study [-]


@dataclass(frozen=True)
class StudyPoint:
    """One run of a study: its place, its swept values and its validated config."""

    index: int  #: 0 … n_runs − 1, in run order
    point: int  #: the point (repeats share it) [-]
    repeat: int  #: 0 … repeats − 1 [-]
    params: dict[str, Any]  #: swept path → value
    config: RunConfig

    def stored(self) -> dict[str, Any]:
        """The point as a run stores it (``study_point``)."""
        return {
            "index": self.index,
            "point": self.point,
            "repeat": self.repeat,
            "seed": self.config.seed,
            "params": self.params,
        }


class StudyInvalid(ValueError):  # noqa: N818 - reads better at the call site
    """A study is refused before anything runs (-> 422).

    Attributes:
        issues: ``[{"loc", "msg", "type"}]`` naming the field (under the spec) and the
            offending values, as FastAPI's 422 bodies.
    """

    def __init__(self, issues: list[dict[str, Any]]) -> None:
        super().__init__("; ".join(f"{'.'.join(map(str, i['loc']))}: {i['msg']}" for i in issues))
        self.issues = issues


def _issue(loc: Sequence[str | int], msg: str, kind: str = "value_error") -> dict[str, Any]:
    return {"loc": list(loc), "msg": excerpt(msg, 400), "type": kind}


def apply_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``path`` (dotted, integers index lists) in ``data``, a dumped RunConfig, in place.

    The mappings and lists along the path are replaced by copies (``data`` may share the
    others with another config). A missing key is created in a mapping (RunConfig's
    validation refuses unknown ones).

    Raises:
        ValueError: the path leads through something that is not a mapping or a list, or
            a list position does not exist.
    """
    parts = path.split(".")
    node: Any = data
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        where = ".".join(parts[: i + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ValueError(
                    f"{path}: {'.'.join(parts[:i]) or path} has {len(node)} entries, "
                    f"so {part!r} is not a position in it (0 … {len(node) - 1})"
                )
            key: Any = int(part)
        elif isinstance(node, dict):
            if part.isdigit() and part not in node:
                raise ValueError(f"{path}: {'.'.join(parts[:i])} is not a list")
            key = part
        else:
            raise ValueError(f"{path}: {'.'.join(parts[:i])} is a value, not a group of fields")
        if last:
            node[key] = copy.deepcopy(value)
            return
        if isinstance(node, dict) and key not in node:
            node[key] = {}
        child = node[key]
        if child is None:
            raise ValueError(f"{path}: {where} is null in this config")
        if isinstance(child, dict | list):
            child = node[key] = copy.copy(child)  # copied along the path: the rest is shared
        node = child


SavedPresets = Callable[[str], Mapping[str, Any] | None]
"""``lookup(name)``: a saved preset's config (JSON), or None when there is none."""


def _base_dict(base: StudyBase, saved: SavedPresets | None) -> dict[str, Any]:
    if base.preset in PRESETS:
        data = PRESETS[base.preset][1].model_dump(mode="json")
    else:
        found = saved(base.preset) if saved is not None else None
        if found is None:
            raise StudyInvalid(
                [
                    _issue(
                        ["base", "preset"],
                        f"unknown preset {base.preset!r}: use one of {', '.join(PRESETS)} "
                        "or a saved one (GET /api/presets)",
                    )
                ]
            )
        data = copy.deepcopy(dict(found))
    for path, value in base.overrides.items():
        apply_path(data, path, value)
    return data


def _touches(paths: Sequence[str], field: str) -> bool:
    return any(p.split(".", 1)[0] == field for p in paths)


def _config_dict(
    base: dict[str, Any], overridden: Sequence[str], params: Mapping[str, Any]
) -> dict[str, Any]:
    data = dict(base)  # apply_path copies what it changes
    for path, value in params.items():
        apply_path(data, path, value)
    init = data.get("J0_init")
    explore = isinstance(init, dict) and init.get("kind") == "explore"
    if explore and not _touches([*overridden, *params], "J0"):
        data["J0"] = None  # Ĵ(0) will be measured: the preset's own J0 does not apply
    return data


def _fmt(value: Any) -> str:
    return excerpt(repr(value) if isinstance(value, str) else str(value), 60)


def _describe(params: Mapping[str, Any]) -> str:
    return ", ".join(f"{p}={_fmt(v)}" for p, v in params.items()) or "the base"


def _owner_loc(spec: StudySpec, path: str | None) -> list[str | int]:
    """Where in the spec a field is set: the sweeping part, else the base."""
    if path is not None:
        for swept in spec.grid:
            if _overlap(swept, path):
                return ["grid", swept]
        for swept in dict.fromkeys(p for run in spec.runs for p in run):
            if _overlap(swept, path):
                return ["runs", swept]
        if spec.random is not None:
            for swept in spec.random.fields:
                if _overlap(swept, path):
                    return ["random", "fields", swept]
        for given in spec.base.overrides:
            if _overlap(given, path):
                return ["base", "overrides", given]
        return ["base", "overrides", path]
    return ["base"]


def _config_issues(
    spec: StudySpec, exc: ValidationError, point: int, params: Mapping[str, Any]
) -> list[dict[str, Any]]:
    out = []
    for err in exc.errors(include_url=False, include_context=False, include_input=False):
        loc = ".".join(str(p) for p in err["loc"] if not str(p).startswith("function-"))
        msg = str(err["msg"]).removeprefix("Value error, ")
        field = loc or named_field(msg)
        named = f"{loc}: " if loc else ""
        text = f"point {point} ({_describe(params)}): {named}{msg}"
        out.append(_issue(_owner_loc(spec, field), text, str(err["type"])))
    return out


def expand(
    spec: StudySpec, limits: StudyLimits | None = None, saved: SavedPresets | None = None
) -> list[StudyPoint]:
    """Every run of the study with its validated config, in run order.

    ``saved`` looks up a preset that is not built in (the server's saved presets).

    Raises:
        StudyInvalid: too many runs, a config that does not validate (the field and the
            point's values named), a run over the server's limits, or ``pace`` realtime.
    """
    limits = limits or StudyLimits()
    n = spec.count()
    if n > limits.max_runs:
        parts = [f"{len(v)} {p}" for p, v in spec.grid.items()]
        if spec.runs:
            parts.insert(0, f"{len(spec.runs)} runs")
        if spec.random is not None:
            parts.append(f"{spec.random.count} random")
        if spec.repeats > 1:
            parts.append(f"{spec.repeats} repeats")
        raise StudyInvalid(
            [
                _issue(
                    [],
                    f"the study has {n:,} runs ({' × '.join(parts)}): more than this server's "
                    f"limit of {limits.max_runs:,}",
                    "limit_exceeded",
                )
            ]
        )
    try:
        base = _base_dict(spec.base, saved)
    except StudyInvalid:
        raise
    except ValueError as exc:
        raise StudyInvalid([_issue(["base", "overrides"], str(exc))]) from exc
    overridden = list(spec.base.overrides)
    issues: list[dict[str, Any]] = []
    out: list[StudyPoint] = []
    total_cycles = 0
    validated: dict[str, RunConfig] = {}
    for p, params in enumerate(spec.points()):
        try:
            data = _config_dict(base, overridden, params)
        except ValueError as exc:
            path = str(exc).split(":", 1)[0]
            issues.append(_issue(_owner_loc(spec, path), f"point {p} ({_describe(params)}): {exc}"))
            if len(issues) >= MAX_ISSUES:
                break
            continue
        for r in range(spec.repeats):
            data_r = data if r == 0 else {**data, "seed": int(data.get("seed", 0)) + r}
            try:
                config = _validate(data_r, validated)
            except ValidationError as exc:
                issues += _config_issues(spec, exc, p, params)
                break
            problem = _limit_problem(config, limits)
            if problem is not None:
                issues.append(
                    _issue(
                        _owner_loc(spec, problem[0]),
                        f"point {p} ({_describe(params)}): {problem[1]}",
                        "limit_exceeded",
                    )
                )
                break
            total_cycles += config.n_cycles
            out.append(StudyPoint(len(out), p, r, dict(params), config))
        if len(issues) >= MAX_ISSUES:
            break
    cap = limits.max_study_samples
    if not issues and cap is not None and total_cycles > cap:
        issues.append(
            _issue(
                [],
                f"the study's runs have {total_cycles:,} control cycles in all: more than "
                f"this server's limit of {limits.max_study_samples:,} samples per study",
                "limit_exceeded",
            )
        )
    if issues:
        raise StudyInvalid(issues[:MAX_ISSUES])
    return out


def _validate(data: dict[str, Any], cache: dict[str, RunConfig]) -> RunConfig:
    """RunConfig.model_validate, remembering configs already seen (repeats, equal points)."""
    import json

    key = json.dumps(data, sort_keys=True, separators=(",", ":"))
    config = cache.get(key)
    if config is None:
        config = cache[key] = RunConfig.model_validate(data)
    return config


def _limit_problem(config: RunConfig, limits: StudyLimits) -> tuple[str, str] | None:
    if config.pace != "fast":
        return "pace", "pace: a study's runs run at pace 'fast' (realtime is for watching one run)"
    if limits.max_duration_s is not None and config.duration_s > limits.max_duration_s:
        return (
            "duration_s",
            f"duration_s: {config.duration_s:g} s is longer than this server's limit of "
            f"{limits.max_duration_s:g} s",
        )
    if limits.max_samples is not None and config.n_cycles > limits.max_samples:
        return (
            "duration_s",
            f"duration_s: {config.n_cycles} control cycles exceed this server's limit of "
            f"{limits.max_samples} samples per run",
        )
    return None


# --- units of a field path ---------------------------------------------------------------
_UNIT = re.compile(r"\[([^\[\]]*)\]")
_ALPHA_UNITS = ("-", "deg²", "-")


def _unit_of(description: str | None) -> str | None:
    if not description:
        return None
    found = _UNIT.findall(description)
    return found[-1] if found else None


def _models(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models an annotation may hold (through Optional, unions, Annotated)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    origin = typing.get_origin(annotation)
    if origin is Annotated:
        return _models(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        return [m for a in typing.get_args(annotation) for m in _models(a)]
    if origin in (list, tuple, dict):
        return [m for a in typing.get_args(annotation) for m in _models(a)]
    return []


def path_unit(path: str) -> str:
    """The unit of a RunConfig field path, from the field's description ('-' if none).

    ``alpha.0`` … ``alpha.2`` are α1 [-], α2 [deg²], α3 [-].
    """
    parts = path.split(".")
    if path == "alpha":
        return ", ".join(_ALPHA_UNITS)
    if parts[0] == "alpha" and len(parts) == 2 and parts[1].isdigit() and int(parts[1]) < 3:
        return _ALPHA_UNITS[int(parts[1])]
    models: list[type[BaseModel]] = [RunConfig]
    unit: str | None = None
    for part in parts:
        if part.isdigit():
            continue
        info = next((m.model_fields[part] for m in models if part in m.model_fields), None)
        if info is None:
            break  # a mapping key (e.g. a joint name): the unit stays the mapping's
        unit = _unit_of(info.description) or unit
        models = _models(info.annotation)
    return unit or "-"
