"""The campaign file: a base scenario, its dispersions, the samples, the metrics and the
success criterion (typed and validated like a scenario, :mod:`tsrsim.scenario.typed`).

::

    name: detumble_inertia
    scenario: detumble               # a path (relative to this file) or a bundled name
    overrides: {duration_s: 30.0}    # fixed changes to the base, every sample
    samples: 200                     # random samples (per grid point when there are grids)
    seed: 1
    sampling: random                 # random | lhs (Latin hypercube over the continuous draws)
    dispersions:                     # any scenario key; 'scenario' picks the base file
      dual_arm.target.mass_kg: {dist: normal, mean: 1.0, std: 0.05, relative: true}
      controller.name: {dist: choice, values: [artc, tc]}
      tsr.contact.k_N_m: {dist: grid, values: [250.0, 500.0, 1000.0]}
    metrics: [momentum_reduction]    # metrics the report details (the table has them all)
    success:                         # every condition holds, and the run completed
      - {metric: momentum_reduction, op: ">=", value: 0.99}
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from tsrsim.errors import ScenarioError
from tsrsim.scenario.typed import from_data, spec, to_data

_PKG = Path(__file__).resolve().parent.parent


def campaigns_dir() -> Path | None:
    """The bundled campaign files (the repository's ``campaigns/``, or a wheel's ``_data``)."""
    for candidate in (_PKG / "_data" / "campaigns", _PKG.parent / "campaigns"):
        if candidate.is_dir():
            return candidate
    return None


def bundled_campaigns() -> dict[str, Path]:
    d = campaigns_dir()
    return {} if d is None else {p.stem: p for p in sorted(d.glob("*.yaml"))}


def resolve_campaign(name_or_path: str | Path) -> Path:
    """A path as given if it exists, else a bundled campaign by name (with or without .yaml)."""
    from tsrsim.paths import resolve_bundled

    return resolve_bundled(name_or_path, bundled_campaigns)


# --- dispersions -------------------------------------------------------------------------

def _check_interval(low: float, high: float) -> None:
    if not high > low:
        raise ValueError(f"expected high > low, got low {low:g}, high {high:g}")


@dataclass(frozen=True, kw_only=True)
class Uniform:
    """x ~ U(low, high)."""
    dist: str = spec("uniform", doc="uniform")
    low: float = spec(doc="lower bound")
    high: float = spec(doc="upper bound (> low)")
    relative: bool = spec(False, doc="the draw multiplies the base scenario's value of the key")

    def __post_init__(self):
        _check_interval(self.low, self.high)


@dataclass(frozen=True, kw_only=True)
class Normal:
    """x ~ N(mean, std^2)."""
    dist: str = spec("normal", doc="normal")
    mean: float = spec(doc="mean")
    std: float = spec(doc="standard deviation", gt=0.0)
    relative: bool = spec(False, doc="the draw multiplies the base scenario's value of the key")


@dataclass(frozen=True, kw_only=True)
class TruncatedNormal:
    """x ~ N(mean, std^2) conditioned on low <= x <= high."""
    dist: str = spec("truncated_normal", doc="truncated normal")
    mean: float = spec(doc="mean of the untruncated normal")
    std: float = spec(doc="standard deviation of the untruncated normal", gt=0.0)
    low: float = spec(doc="lower bound")
    high: float = spec(doc="upper bound (> low)")
    relative: bool = spec(False, doc="the draw multiplies the base scenario's value of the key")

    def __post_init__(self):
        _check_interval(self.low, self.high)


@dataclass(frozen=True, kw_only=True)
class LogNormal:
    """ln x ~ N(mu, sigma^2) (median e^mu)."""
    dist: str = spec("lognormal", doc="lognormal")
    mu: float = spec(doc="mean of ln x")
    sigma: float = spec(doc="standard deviation of ln x", gt=0.0)
    relative: bool = spec(False, doc="the draw multiplies the base scenario's value of the key")


@dataclass(frozen=True, kw_only=True)
class Choice:
    """x one of ``values``, with probabilities ``weights`` (normalised; default equal)."""
    dist: str = spec("choice", doc="choice")
    values: tuple[Any, ...] = spec(doc="the values")
    weights: tuple[float, ...] | None = spec(None, doc="relative weights, one per value", ge=0.0)

    def __post_init__(self):
        if not self.values:
            raise ValueError("expected at least one value")
        if self.weights is not None:
            if len(self.weights) != len(self.values):
                raise ValueError(f"expected {len(self.values)} weights (one per value), got {len(self.weights)}")
            if not sum(self.weights) > 0:
                raise ValueError("expected weights with a positive sum")


@dataclass(frozen=True, kw_only=True)
class Grid:
    """Every value, in a full-factorial sweep with the other grids."""
    dist: str = spec("grid", doc="grid")
    values: tuple[Any, ...] = spec(doc="the values of the sweep")

    def __post_init__(self):
        if not self.values:
            raise ValueError("expected at least one value")


DISTRIBUTIONS = {"uniform": Uniform, "normal": Normal, "truncated_normal": TruncatedNormal,
                 "lognormal": LogNormal, "choice": Choice, "grid": Grid}
CONTINUOUS = (Uniform, Normal, TruncatedNormal, LogNormal)


@dataclass(frozen=True)
class Condition:
    """One condition of the success criterion: ``metric op value``."""
    metric: str = spec(doc="a metric of the run's summary (nested ones dotted: torque_peak.base_torque)")
    op: Literal[">=", ">", "<=", "<", "==", "!="] = spec(doc="comparison")
    value: Any = spec(doc="the number (or true/false, or a string) compared with")

    def holds(self, x) -> bool:
        if x is None or (isinstance(x, float) and math.isnan(x)):
            return False
        try:
            return {">=": x >= self.value, ">": x > self.value, "<=": x <= self.value, "<": x < self.value,
                    "==": x == self.value, "!=": x != self.value}[self.op]
        except TypeError:
            return False

    def __str__(self):
        return f"{self.metric} {self.op} {self.value}"


@dataclass(frozen=True)
class CampaignFile:
    """The keys of a campaign file (``dispersions`` checked per distribution)."""
    name: str = spec(doc="campaign name (the default output folder runs/campaigns/<name>/)")
    scenario: str = spec(doc="base scenario: a path relative to the campaign file, or a bundled name")
    description: str = spec("", doc="one-line description")
    overrides: dict[str, Any] = spec(default_factory=dict, doc="fixed scenario changes for every sample (dotted keys)")
    samples: int = spec(1, doc="random samples (per grid point when there are grid dispersions)", ge=1)
    seed: int = spec(0, doc="the campaign's seed (samples and per-sample scenario seeds derive from it)", ge=0)
    sampling: Literal["random", "lhs"] = spec("random", doc="random draws, or a Latin hypercube over them")
    dispersions: dict[str, Any] = spec(default_factory=dict, doc="scenario key -> distribution")
    metrics: tuple[str, ...] = spec(default_factory=tuple, doc="metrics detailed by the report (default: every numeric one)")
    success: tuple[Condition, ...] = spec(default_factory=tuple, doc="conditions that all hold for a success")


@dataclass(frozen=True)
class Campaign:
    """A validated campaign: the file's keys, the dispersions typed, the base resolved."""
    name: str
    description: str
    source: str
    base: str                 # the base scenario as resolved (a path, or a bundled name)
    overrides: dict
    samples: int
    seed: int
    sampling: str
    dispersions: dict          # key -> Uniform | Normal | ... (file order)
    metrics: tuple
    success: tuple
    base_values: dict = field(default_factory=dict, compare=False)  # (scenario, key) -> base value

    @property
    def grid_keys(self) -> list[str]:
        return [k for k, d in self.dispersions.items() if isinstance(d, Grid)]

    @property
    def random_keys(self) -> list[str]:
        return [k for k, d in self.dispersions.items() if not isinstance(d, Grid)]

    @property
    def n_grid(self) -> int:
        return math.prod(len(self.dispersions[k].values) for k in self.grid_keys)

    @property
    def n_total(self) -> int:
        return self.n_grid * self.samples

    def to_data(self) -> dict:
        """The resolved campaign as plain data (campaign.json)."""
        return {"name": self.name, "description": self.description, "source": self.source, "scenario": self.base,
                "overrides": dict(self.overrides), "samples": self.samples, "seed": self.seed,
                "sampling": self.sampling, "dispersions": {k: to_data(d) for k, d in self.dispersions.items()},
                "metrics": list(self.metrics), "success": [to_data(c) for c in self.success],
                "n_grid": self.n_grid, "n_total": self.n_total}


def _read(path: Path) -> dict:
    from tsrsim.scenario.loader import _read_yaml  # the scenario files' reader: same errors, 'extends'

    return _read_yaml(path)


def parse_dispersion(source: str, key: str, data) -> Any:
    """The dispersion of scenario ``key`` given as ``data`` in a campaign file (or an environment's
    ``dispersions``) at ``source``: a distribution or a Grid; ScenarioError naming the key."""
    where = f"dispersions.{key}"
    if not isinstance(data, dict):
        raise ScenarioError(source, where, f"expected a mapping with 'dist' (one of: {', '.join(DISTRIBUTIONS)}), got {data!r}")
    dist = data.get("dist")
    if dist not in DISTRIBUTIONS:
        raise ScenarioError(source, f"{where}.dist", f"expected one of: {', '.join(DISTRIBUTIONS)}, got {dist!r}")
    return from_data(DISTRIBUTIONS[dist], data, source, where)


def _base_path(source: Path, scenario: str) -> str:
    near = source.parent / scenario
    return str(near.resolve()) if near.exists() else scenario


def load_campaign(name_or_path: str | Path, *, samples: int | None = None) -> Campaign:
    """Read, validate and resolve a campaign file (``samples`` replaces the file's).

    Every dispersed key is checked against the scenario schema at load, with a value of its
    distribution (every value of a choice or a grid): a bad key is the campaign file's error."""
    path = resolve_campaign(name_or_path)
    src = str(path)
    if not path.exists():
        raise ScenarioError(src, "", "file not found (give a path or a bundled campaign name in campaigns/)")
    data = _read(path)
    disp_data = data.get("dispersions") or {}
    if not isinstance(disp_data, dict):
        raise ScenarioError(src, "dispersions", f"expected a mapping of scenario keys to distributions, got {disp_data!r}")
    cf = from_data(CampaignFile, data, src)
    if samples is not None:
        if not isinstance(samples, int) or samples < 1:
            raise ScenarioError("--samples", "", f"expected an integer >= 1, got {samples!r}")
        cf = CampaignFile(**{**{k: getattr(cf, k) for k in CampaignFile.__dataclass_fields__}, "samples": samples})
    dispersions = {str(k): parse_dispersion(src, str(k), v) for k, v in disp_data.items()}
    for key in dispersions:
        if key in cf.overrides:
            raise ScenarioError(src, f"dispersions.{key}", "also given in 'overrides'; give each key once")
        if key == "seed":
            raise ScenarioError(src, "dispersions.seed", "the per-sample seed derives from the campaign's seed")
    scen = dispersions.get("scenario")
    if scen is not None and not isinstance(scen, (Choice, Grid)):
        raise ScenarioError(src, "dispersions.scenario", "expected a choice or a grid of scenario files")
    camp = Campaign(name=cf.name, description=cf.description, source=src, base=_base_path(path, cf.scenario),
                    overrides=dict(cf.overrides), samples=cf.samples, seed=cf.seed, sampling=cf.sampling,
                    dispersions=dispersions, metrics=cf.metrics, success=cf.success)
    if scen is not None:
        camp = Campaign(**{**camp.__dict__, "dispersions": {
            **dispersions, "scenario": type(scen)(**{**scen.__dict__, "values": tuple(
                _base_path(path, str(v)) for v in scen.values)})}})
    _check(camp)
    return camp


def key_value(data: dict, key: str):
    """The value of the dotted scenario ``key`` in the scenario mapping ``data``, or None where it is not given."""
    from tsrsim.scenario.loader import get_key, split_key

    try:
        return get_key(data, split_key(key))
    except ScenarioError:
        return None


def _check(camp: Campaign) -> None:
    """Load the base scenario(s) with every fixed override and a value of every dispersion;
    record the base values of the relative dispersions."""
    from tsrsim.scenario import load_scenario

    src = camp.source
    scen = camp.dispersions.get("scenario")
    bases = list(scen.values) if scen is not None else [camp.base]
    for base in bases:
        try:
            sc = load_scenario(base, camp.overrides)
        except ScenarioError as exc:
            key = "scenario" if not exc.key or exc.key == "(top level)" else f"overrides.{exc.key}"
            raise ScenarioError(src, key, f"{exc.source}: {exc.expected}") from None
        data = sc.to_data()
        for key, d in camp.dispersions.items():
            if key == "scenario":
                continue
            if getattr(d, "relative", False):
                b = key_value(data, key)
                if not isinstance(b, (int, float)) or isinstance(b, bool):
                    raise ScenarioError(src, f"dispersions.{key}", f"relative: expected a number in the base "
                                                                   f"scenario {base}, got {b!r}")
                camp.base_values[(base, key)] = float(b)
            trial = list(d.values) if isinstance(d, (Choice, Grid)) else [_typical(d) * camp.base_values.get((base, key), 1.0)]
            for v in trial:
                try:
                    load_scenario(base, {**camp.overrides, key: v})
                except ScenarioError as exc:
                    raise ScenarioError(src, f"dispersions.{key}", f"value {v!r}: {exc.expected}") from None


def _typical(d) -> float:
    if isinstance(d, (Uniform, TruncatedNormal)):
        return 0.5 * (d.low + d.high)
    if isinstance(d, Normal):
        return d.mean
    return math.exp(d.mu)
