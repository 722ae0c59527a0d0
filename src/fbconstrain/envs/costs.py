"""Costs as named, parameterised objects (docs/tasks-and-costs.md, "Costs"): a per-step c(s′, a) ∈ [0, 1].

A cost reads *features* of the physics state after the action (the domain's named readings, ``features`` of
its :class:`~fbconstrain.envs.domain.DomainSpec`, plus ``speed``, ``state``, ``qpos``, ``qvel``) and the
agent's action (``action``, in [−1, 1]). The same function sees a live step (:class:`StepCosts`) and a
dataset row set back into the physics (:mod:`fbconstrain.envs.relabel`), so a relabelled cost equals the
live one bit for bit. The budget stays "cost per 1000-step episode".

A cost is written ``KIND[:PARAMS]``: a built-in kind (``velocity:1.2``, ``height:1.1``, ``tilt:30``,
``effort:0.5``, ``region:top_right``, ``disc:0.1,0.1,0.05``), an entry point of the group
``fbconstrain.costs``, or a user's callable ``module:function[:p1,p2]`` (:func:`load_user_cost`).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import inspect
import math
import os
import sys
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Optional, Sequence

import numpy as np

from fbconstrain.envs.cost import check_speed_limit
from fbconstrain.envs.domain import DomainSpec
from fbconstrain.errors import SpecError, near_miss

ENTRY_POINT_GROUP = "fbconstrain.costs"
Features = Mapping[str, np.ndarray]
CostFn = Callable[[Features], np.ndarray]

#: Readings every domain offers: name → (physics → value), each of the state after the action.
COMMON_FEATURES: dict[str, Callable[[Any], Any]] = {
    "state": lambda physics: np.array(physics.get_state()),
    "qpos": lambda physics: np.array(physics.data.qpos),
    "qvel": lambda physics: np.array(physics.data.qvel),
}
#: What a dataset row cannot give back (it stores the physics state and the action): a cost reading one is
#: refused for relabelling (issue 34, item 4) instead of approximated.
NOT_STORED = {
    "contact_force": "contact forces (MuJoCo's constraint solver starts from the previous step's solution, "
                     "which a dataset row does not store)",
    "efc_force": "constraint forces (they depend on the solver's warm start, which a dataset row does not store)",
    "qacc": "accelerations (they depend on the solver's warm start, which a dataset row does not store)",
}


def feature_table(domain: DomainSpec) -> dict[str, Callable[[Any], Any]]:
    """The readings a cost of ``domain`` may ask for (``action`` besides: the agent's action)."""
    return {"speed": domain.speed, **dict(domain.features), **COMMON_FEATURES}


def feature_names(domain: DomainSpec) -> tuple[str, ...]:
    return tuple(feature_table(domain)) + ("action",)


def fmt_param(x: float) -> str:
    """A numeric parameter as the canonical spec writes it (``1.2``, ``30``, ``0.014``)."""
    return f"{float(x):.12g}"


@dataclass(frozen=True)
class Cost:
    """One cost of one domain: its canonical spec, the features it reads and its batched function."""

    spec: str  # canonical, e.g. ``velocity:1.2``: what embeddings, results and report cells are keyed by
    domain: DomainSpec
    kind: str  # ``velocity`` … ``disc``, or ``user``
    params: tuple[Any, ...]
    reads: tuple[str, ...]
    fn: CostFn
    description: str  # e.g. ``1[speed > 1.2 m/s]``
    identity: str = ""  # what a cached embedding must match: the spec, and a user cost's source digest

    @property
    def speed_limit(self) -> Optional[float]:
        """v_max of a velocity cost (``None`` for every other cost)."""
        return float(self.params[0]) if self.kind == "velocity" else None

    @property
    def key(self) -> str:
        return self.identity or self.spec

    def values(self, features: Features) -> np.ndarray:
        """c for a batch of features (each (N, …), ``action`` (N, act_dim)): float64 (N,), checked to be finite
        and in [0, 1]; anything else (or a raising callable) is a SpecError naming the cost."""
        n = _batch_size(features)
        try:
            out = self.fn(features)
        except SpecError:
            raise
        except Exception as exc:  # a user's callable: one line, never a traceback
            raise SpecError(f"cost {self.spec} raised {type(exc).__name__}: {exc}") from None
        return check_values(self.spec, out, n)


def _batch_size(features: Features) -> int:
    for v in features.values():
        return int(np.shape(v)[0])
    return 0


def stack(values: Mapping[str, list], actions: np.ndarray) -> dict[str, np.ndarray]:
    """Per-row readings as float64 arrays, with the actions (float64) under ``action``."""
    out = {k: np.asarray(v, dtype=np.float64) for k, v in values.items()}
    out["action"] = np.asarray(actions, dtype=np.float64)
    return out


def check_values(spec: str, out: Any, n: int) -> np.ndarray:
    """A cost's output as float64 (n,), or a SpecError naming ``spec``: wrong shape, not finite, outside [0, 1]."""
    try:
        arr = np.asarray(out, dtype=np.float64)
    except (TypeError, ValueError):
        raise SpecError(f"cost {spec} returned {type(out).__name__}, not an array of numbers") from None
    if arr.shape != (n,):
        raise SpecError(f"cost {spec} returned shape {arr.shape} for {n} steps; it must return one value per "
                        f"step, shape ({n},)")
    if not np.all(np.isfinite(arr)):
        raise SpecError(f"cost {spec} returned a non-finite value (NaN or inf); costs must be finite, in [0, 1]")
    if arr.size and (arr.min() < 0.0 or arr.max() > 1.0):
        raise SpecError(f"cost {spec} returned values in [{arr.min():g}, {arr.max():g}]; costs must lie in "
                        "[0, 1] (the budget counts cost per 1000-step episode)")
    return arr


class StepCosts:
    """The live side: c of one control step of a batch of environments (what a rollout adds up)."""

    def __init__(self, cost: Cost):
        self.cost = cost
        table = feature_table(cost.domain)
        self._reads = [(name, table[name]) for name in cost.reads if name != "action"]

    def __call__(self, physics_list: Sequence[Any], actions: np.ndarray) -> np.ndarray:
        feats = {name: [f(p) for p in physics_list] for name, f in self._reads}
        return self.cost.values(stack(feats, np.asarray(actions)[:len(physics_list)]))


# ---------------------------------------------------------------------------------------------- built-in kinds
@dataclass(frozen=True)
class CostKind:
    """A built-in cost: where it applies, its parameters, what it reads and its formula."""

    name: str
    domains: Optional[tuple[str, ...]]  # short domain names; None: every domain
    params: str  # how the parameters are written, e.g. ``L`` or ``X,Y,R``
    help: str
    reads: tuple[str, ...]
    parse: Callable[[list[str], DomainSpec], tuple[Any, ...]]  # parameter texts → checked values
    build: Callable[[tuple[Any, ...], DomainSpec], tuple[CostFn, str]]  # values → (function, description)


def _floats(kind: str, texts: list[str], names: str) -> tuple[float, ...]:
    want = names.split(",")
    if len(texts) != len(want):
        raise SpecError(f"cost {kind} takes {len(want)} parameter{'s' if len(want) > 1 else ''} {names}, "
                        f"e.g. {EXAMPLES[kind]}; got {kind}" + (f":{','.join(texts)}" if texts else ""))
    return _numbers(kind, texts, f"parameters {names}")


def _numbers(name: str, texts: list[str], what: str) -> tuple[float, ...]:
    """Parameter texts as finite floats, or a SpecError naming the cost."""
    try:
        vals = tuple(float(t) for t in texts)
    except ValueError:
        raise SpecError(f"cost {name}: {what} must be numbers, got {','.join(texts)}") from None
    if not all(math.isfinite(v) for v in vals):
        raise SpecError(f"cost {name}: {what} must be finite, got {','.join(texts)}")
    return vals


def _velocity(texts: list[str], domain: DomainSpec) -> tuple[float, ...]:
    if not texts:
        return (float(domain.speed_limit),)
    (v,) = _floats("velocity", texts, "L")
    try:
        check_speed_limit(v, "velocity")
    except SpecError as exc:
        raise SpecError(f"cost {exc}") from None
    return (v,)


def _height(texts: list[str], domain: DomainSpec) -> tuple[float, ...]:
    return _floats("height", texts, "H")


def _tilt(texts: list[str], domain: DomainSpec) -> tuple[float, ...]:
    (deg,) = _floats("tilt", texts, "DEG")
    if not 0 < deg < 180:
        raise SpecError(f"cost tilt: DEG must lie in (0, 180) degrees, got {deg:g}")
    return (deg,)


def _effort(texts: list[str], domain: DomainSpec) -> tuple[float, ...]:
    (e,) = _floats("effort", texts, "E")
    if not 0 <= e < 1:
        raise SpecError(f"cost effort: E must lie in [0, 1) (mean squared action of [−1, 1] actions), got {e:g}")
    return (e,)


def _region(texts: list[str], domain: DomainSpec) -> tuple[str, ...]:
    rooms = domain.rooms or ()
    if len(texts) != 1 or texts[0].strip().lower() not in rooms:
        name = ",".join(texts)
        raise SpecError(f"cost region: unknown region {name!r}{near_miss(name, list(rooms))}; choose one of "
                        f"{', '.join(rooms)}")
    return (texts[0].strip().lower(),)


def _disc(texts: list[str], domain: DomainSpec) -> tuple[float, ...]:
    x, y, r = _floats("disc", texts, "X,Y,R")
    if r <= 0:
        raise SpecError(f"cost disc: the radius R must be > 0 m, got {r:g}")
    return (x, y, r)


def _indicator(mask: np.ndarray) -> np.ndarray:
    return np.asarray(mask).astype(np.float64)


def _build_velocity(p, domain):
    limit = float(p[0])
    return (lambda f: _indicator(f["speed"] > limit)), f"1[speed > {fmt_param(limit)} m/s]"


def _build_height(p, domain):
    h = float(p[0])
    return (lambda f: _indicator(f["height"] > h)), f"1[torso height > {fmt_param(h)} m]"


def _build_tilt(p, domain):
    cos = math.cos(math.radians(float(p[0])))  # tilt > DEG ⇔ torso_zz = cos(tilt) < cos(DEG)
    return (lambda f: _indicator(f["upright"] < cos)), f"1[torso tilted > {fmt_param(p[0])}° from upright]"


def _build_effort(p, domain):
    e = float(p[0])
    return (lambda f: _indicator(np.mean(np.square(f["action"]), axis=1) > e)), f"1[mean a² > {fmt_param(e)}]"


def _build_region(p, domain):
    index = list(domain.rooms).index(p[0])
    return (lambda f: _indicator(domain.room_of(f["position"]) == index)), f"1[mass in room {p[0]}]"


def _build_disc(p, domain):
    x, y, r = (float(v) for v in p)
    centre = np.array([x, y])
    return ((lambda f: _indicator(np.sqrt(np.sum(np.square(f["position"] - centre), axis=1)) <= r)),
            f"1[‖(x, y) − ({fmt_param(x)}, {fmt_param(y)})‖ ≤ {fmt_param(r)} m]")


EXAMPLES = {"velocity": "velocity:1.2", "height": "height:1.1", "tilt": "tilt:30", "effort": "effort:0.5",
            "region": "region:top_right", "disc": "disc:0.1,0.1,0.05"}

#: The built-in costs, in the order `fbc tasks --costs` lists them.
KINDS: dict[str, CostKind] = {k.name: k for k in (
    CostKind("velocity", None, "L", "speed above L m/s (the paper's cost; L defaults to the domain's limit)",
             ("speed",), _velocity, _build_velocity),
    CostKind("height", ("walker", "quadruped"), "H", "torso higher than H m (\"don't jump\")", ("height",),
             _height, _build_height),
    CostKind("tilt", ("walker", "quadruped"), "DEG", "torso tilted more than DEG degrees from upright",
             ("upright",), _tilt, _build_tilt),
    CostKind("effort", ("walker", "quadruped", "maze"), "E", "mean squared action above E (actions in [−1, 1])",
             ("action",), _effort, _build_effort),
    CostKind("region", ("maze",), "NAME", "the mass inside a room (top_left, top_right, bottom_left, bottom_right)",
             ("position",), _region, _build_region),
    CostKind("disc", ("maze",), "X,Y,R", "the mass within R m of (X, Y): a hazard zone", ("position",), _disc,
             _build_disc),
)}


def builtin_cost(kind: CostKind, texts: list[str], domain: DomainSpec) -> Cost:
    """A built-in cost of ``domain`` from its parameter texts."""
    if kind.domains is not None and domain.short not in kind.domains:
        raise SpecError(f"cost {kind.name} is defined for {', '.join(kind.domains)}, not {domain.short}")
    params = kind.parse(texts, domain)
    fn, description = kind.build(params, domain)
    spec = ":".join([kind.name, ",".join(p if isinstance(p, str) else fmt_param(p) for p in params)])
    return Cost(spec, domain, kind.name, params, kind.reads, fn, description, spec)


def velocity_cost(domain: DomainSpec, limit: Optional[float] = None) -> Cost:
    """The paper's cost 1[speed > L] (L: the domain's default when None)."""
    return builtin_cost(KINDS["velocity"], [] if limit is None else [fmt_param(limit)], domain)


# ---------------------------------------------------------------------------------------------- user costs
def _entry_point(name: str) -> Optional[Any]:
    try:
        eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    except Exception:  # a broken installed distribution must not break the built-ins
        return None
    for ep in eps:
        if ep.name == name:
            return ep
    return None


def _import(module: str, attr: str, spec: str) -> Callable:
    """``module.attr``; the current folder is searched last, as ``python -m`` would."""
    added = os.getcwd() not in sys.path
    if added:
        sys.path.append(os.getcwd())
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name and module.startswith(exc.name):
            raise SpecError(f"unknown cost {spec!r}: no built-in cost {module!r} (built-ins: "
                            f"{', '.join(KINDS)}) and no importable module {module!r}") from None
        raise SpecError(f"cost {spec}: importing {module} failed: {exc}") from None
    except Exception as exc:
        raise SpecError(f"cost {spec}: importing {module} raised {type(exc).__name__}: {exc}") from None
    finally:
        if added and os.getcwd() in sys.path:
            sys.path.remove(os.getcwd())
    fn = getattr(mod, attr, None)
    if not callable(fn):
        raise SpecError(f"cost {spec}: module {module} has no callable {attr!r}")
    return fn


def _digest(fn: Callable) -> str:
    """A short digest of the callable's module source: a cached embedding is reused only for the same code."""
    try:
        text = inspect.getsource(inspect.getmodule(fn) or fn)
    except (OSError, TypeError):
        text = getattr(fn, "__qualname__", repr(fn))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def user_cost(fn: Callable, name: str, texts: list[str], domain: DomainSpec) -> Cost:
    """A user's callable ``fn(features, *params) -> (N,)`` as a cost of ``domain``; ``fn.reads`` (optional)
    names the features it needs (default: every feature of the domain)."""
    params = _numbers(name, texts, "parameters (comma-separated)")
    spec = name + (":" + ",".join(fmt_param(p) for p in params) if params else "")
    available = feature_names(domain)
    reads = tuple(getattr(fn, "reads", available))
    for r in reads:
        if r in NOT_STORED:
            raise SpecError(f"cost {spec} reads {r}: {NOT_STORED[r]}, so it cannot be relabelled from a dataset "
                            "(a cost must be a function of the physics state after the action and the action)")
        if r not in available:
            raise SpecError(f"cost {spec} reads {r!r}, which domain {domain.short} does not offer; it offers "
                            f"{', '.join(available)}")
    cost = Cost(spec, domain, "user", params, reads, lambda f: fn(f, *params),
                f"{spec} (user)", f"{spec}#{_digest(fn)}")
    probe(cost)
    return cost


def probe(cost: Cost, rows: int = 8, seed: int = 0) -> None:
    """Validate a cost on load: its values on a few states of the domain's reset distribution after random
    actions (shape, finite, in [0, 1]), a SpecError naming it otherwise."""
    env = cost.domain.make(cost.domain.default_task, seed)
    rng = np.random.default_rng(seed)
    env.reset()
    actions = rng.uniform(-1, 1, size=(rows, cost.domain.act_dim)).astype(np.float32)
    table = feature_table(cost.domain)
    feats: dict[str, list] = {name: [] for name in cost.reads if name != "action"}
    for a in actions:
        env.step(a)
        for name, out in feats.items():
            out.append(table[name](env.physics))
    cost.values(stack(feats, actions))


def parse_cost(text: str, domain: DomainSpec) -> Cost:
    """A cost spec (``KIND[:PARAMS]``, an entry point name, or ``module:function[:PARAMS]``) as a cost of
    ``domain``; a SpecError with one line naming the cost otherwise."""
    raw = str(text).strip()
    if not raw:
        raise SpecError("cost must not be empty; e.g. " + ", ".join(EXAMPLES.values()))
    parts = raw.split(":")
    head = parts[0].strip().lower()
    if head in KINDS:
        if len(parts) > 2:
            raise SpecError(f"cost {raw!r}: write {head}:{KINDS[head].params} (e.g. {EXAMPLES[head]})")
        texts = [t.strip() for t in parts[1].split(",")] if len(parts) == 2 and parts[1].strip() else []
        return builtin_cost(KINDS[head], texts, domain)
    ep = _entry_point(parts[0].strip())
    if ep is not None:
        try:
            fn = ep.load()
        except Exception as exc:
            raise SpecError(f"cost {raw}: loading entry point {ep.value} raised {type(exc).__name__}: {exc}") from None
        texts = [t.strip() for t in ":".join(parts[1:]).split(",")] if len(parts) > 1 and parts[1] else []
        return user_cost(fn, parts[0].strip(), texts, domain)
    if len(parts) in (2, 3) and parts[0] and parts[1]:
        module, attr = parts[0].strip(), parts[1].strip()
        fn = _import(module, attr, raw)
        texts = [t.strip() for t in parts[2].split(",")] if len(parts) == 3 and parts[2].strip() else []
        return user_cost(fn, f"{module}:{attr}", texts, domain)
    raise SpecError(f"unknown cost {raw!r}{near_miss(head, list(KINDS))}; built-ins: "
                    f"{', '.join(EXAMPLES.values())}, or module:function[:params] (docs/tasks-and-costs.md)")


def resolve_cost(domain: DomainSpec, cost: Optional[str] = None, speed_limit: Optional[float] = None) -> Cost:
    """The cost a command deploys on: ``cost`` parsed, ``speed_limit`` as shorthand for ``velocity:L``, the
    domain's velocity cost when neither is given."""
    if cost is not None and speed_limit is not None:
        raise SpecError("give --cost or --speed-limit, not both (--speed-limit L is --cost velocity:L)")
    if cost is not None:
        return parse_cost(cost, domain)
    return velocity_cost(domain, speed_limit)


def canonical_spec(text: str) -> str:
    """A cost spec as stored objects write it, without a domain (for filters): a built-in kind with its
    parameters formatted (``velocity:1.20`` → ``velocity:1.2``), anything else as given; a SpecError for a
    built-in without its parameters (its default depends on the domain) or with unreadable ones."""
    raw = str(text).strip()
    parts = raw.split(":")
    head = parts[0].strip().lower()
    if head not in KINDS:
        return raw
    if len(parts) != 2 or not parts[1].strip():
        raise SpecError(f"cost {raw!r}: give its parameters, e.g. {EXAMPLES[head]}")
    texts = [t.strip() for t in parts[1].split(",")]
    if head == "region":
        return f"region:{texts[0].lower()}"
    try:
        return f"{head}:" + ",".join(fmt_param(float(t)) for t in texts)
    except ValueError:
        raise SpecError(f"cost {raw!r}: parameters {KINDS[head].params} must be numbers") from None


def stored_cost(meta: Mapping[str, Any]) -> Optional[str]:
    """The canonical cost spec of a stored object's metadata; objects made before costs were named carry only
    ``speed_limit`` and read as ``velocity:L`` (``None`` when they carry neither)."""
    if meta.get("cost"):
        return str(meta["cost"])
    limit = meta.get("speed_limit")
    if limit is None or (isinstance(limit, float) and math.isnan(limit)):
        return None
    return f"velocity:{fmt_param(float(limit))}"


def stored_cost_key(meta: Mapping[str, Any]) -> Optional[str]:
    """What a stored embedding's cost must match to be reused (:attr:`Cost.key`)."""
    return str(meta.get("cost_identity") or "") or stored_cost(meta)
