"""How a damper model is declared: its parameters, fixed defaults, state slots and kernel, in one place.

A model is one ``ModelDecl`` (in ``identify.models_basic``, ``identify.models_spencer``, ...), listed in
``identify.model_registry.DECLARATIONS``. Its kernel reads parameters and state slots through named
integer constants made from the declaration (``param_slots``, ``state_slots``: namedtuples of ints,
compile-time constants in numba), never by a literal position, so the kernel and the list cannot
disagree. The shared parts are declared here too: the ``coeffs`` header (``HEADER_FIELDS``, constants
``H``), the state slots every model has (``COMMON_STATE``, constants ``S``) and the input dynamics
parameters (``INPUT_PARAMS``: lag tau and rate limit, in the header, not in parameter blocks).

Bounds are functions of the data scales, written ``(factor, scale)`` with ``scale`` a key of
``SCALE_TERMS`` (e.g. ``(20, "c_ref")`` = 20 max|F|/max|v|), so that the README table can print them.
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Scales:
    """Data scales that set the bounds: max |F| (N), max |v| (m/s), max |x| (m), and the span of the
    control input's levels (V or A; 1 when there is one level)."""

    force_n: float
    velocity_m_s: float
    displacement_m: float
    input_span: float = 1.0


#: scale name -> (value of factor a for the data scales s, text for the README); evaluated in the
#: order the bounds were always written in (a * f / x, a / x), so the bounds are the same to the bit
SCALE_TERMS: dict[str, tuple[Callable[[float, Scales], float], str]] = {
    "1": (lambda a, s: a, ""),
    "f": (lambda a, s: a * s.force_n, "F"),
    "v": (lambda a, s: a * s.velocity_m_s, "V"),
    "x": (lambda a, s: a * s.displacement_m, "X"),
    "1/v": (lambda a, s: a / s.velocity_m_s, "/V"),
    "1/x": (lambda a, s: a / s.displacement_m, "/X"),
    "c_ref": (lambda a, s: a * (s.force_n / s.velocity_m_s), "F/V"),
    "k_ref": (lambda a, s: a * s.force_n / s.displacement_m, "F/X"),
    "m_ref": (lambda a, s: a * s.force_n * s.displacement_m / s.velocity_m_s ** 2, "F X/V^2"),
    "u_rate": (lambda a, s: a * s.input_span, "U/s"),
}

Bound = tuple[float, str]


def bound_value(b: Bound, s: Scales) -> float:
    """The value of a bound ``(factor, scale)`` for the data scales ``s``."""
    factor, scale = b
    return float(SCALE_TERMS[scale][0](factor, s))


def bound_text(b: Bound) -> str:
    """``(20, "c_ref")`` -> ``"20 F/V"`` (F, V, X: max |F|, |v|, |x| of the data; U: the input span)."""
    factor, scale = b
    label = SCALE_TERMS[scale][1]
    if not label:
        return f"{factor:g}"
    if factor == 1.0 and not label.startswith("/"):
        return label
    return f"{factor:g}{label}" if label.startswith("/") else f"{factor:g} {label}"


@dataclass(frozen=True)
class ParamDecl:
    """One base parameter. ``varies``: by default it follows the input levels (piecewise/linear),
    otherwise it is one constant; ``fixed``: the value it is fixed at when the caller fixes nothing."""

    name: str
    unit: str
    lo: Bound
    hi: Bound
    default: Bound
    log: bool = False
    description: str = ""
    varies: bool = False
    fixed: float | None = None


@dataclass(frozen=True)
class StateSlot:
    """One state slot of a model: its name and its value on the first call (``"zero"`` or ``"x"``, the
    first displacement)."""

    name: str
    init: str = "zero"
    description: str = ""


@dataclass(frozen=True)
class ModelDecl:
    """A model: name, id (``coeffs[H.MODEL_ID]``), parameters in block order, state slots after the
    common ones, the kernel ``kernel(state, coeffs, x0, v0, x_m, v_m_s, u_eff, dt_s) -> force_n``
    (numba; x0, v0 the previous sample) and the text of its force law for the README."""

    name: str
    model_id: int
    params: tuple[ParamDecl, ...]
    state: tuple[StateSlot, ...]
    kernel: Any
    formula: str
    conventions: dict[str, float] = field(default_factory=dict)  # fixed always, not fit variables

    def __post_init__(self) -> None:
        names = [p.name for p in self.params]
        if len(set(names)) != len(names):
            raise ValueError(f"model '{self.name}': duplicate parameter names {names}")
        for p in self.params:
            if p.name in INPUT_PARAM_NAMES:
                raise ValueError(f"model '{self.name}': '{p.name}' is an input dynamics parameter")
        for s in self.state:
            if s.init not in ("zero", "x"):  # the common slots also start at v and u
                raise ValueError(f"model '{self.name}': state slot '{s.name}' init '{s.init}' not zero/x")

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in COMMON_STATE + self.state)

    @property
    def state_size(self) -> int:
        return len(COMMON_STATE) + len(self.state)

    def default_fixed(self) -> dict[str, float]:
        return {p.name: float(p.fixed) for p in self.params if p.fixed is not None}

    def varying(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params if p.varies)


def constant_name(name: str) -> str:
    """``"gamma_frac"`` -> ``"GAMMA_FRAC"``, ``"q_A"`` -> ``"Q_A"``."""
    return name.upper().replace("-", "_")


def _slots(type_name: str, names: tuple[str, ...], start: int) -> Any:
    fields = [constant_name(n) for n in names]
    return namedtuple(type_name, fields)(*range(start, start + len(fields)))


def param_slots(type_name: str, params: tuple[ParamDecl, ...]) -> Any:
    """Block index of each parameter: ``SPENCER.ALPHA == 0`` (a namedtuple of ints)."""
    return _slots(type_name, tuple(p.name for p in params), 0)


def state_slots(type_name: str, slots: tuple[StateSlot, ...]) -> Any:
    """State index of each model slot, after the common ones: ``SPENCER_STATE.Y == 4``."""
    return _slots(type_name, tuple(s.name for s in slots), len(COMMON_STATE))


def slot_offsets(type_name: str, slots: tuple[StateSlot, ...]) -> Any:
    """Offsets of a group of slots from the group's first one (a kernel part used by several models)."""
    return _slots(type_name, tuple(s.name for s in slots), 0)


#: the coeffs header: (name, meaning); HEADER (8) entries, the parameter blocks follow
HEADER_FIELDS = (
    ("model_id", "model id (`MODEL_IDS`)"),
    ("n_params", "number of base parameters P"),
    ("input_lag_s", "input lag time constant tau (s): du_eff/dt = (u - u_eff)/tau; 0 = none"),
    ("substep_criterion", "sub-step criterion (spencer: max h (k0 + alpha A)/(c0 + c1) per sub-step; "
                          "n != 1, 2: also max A ds)"),
    ("max_substeps", "max sub-steps per call"),
    ("frozen_rate", "0 in exports (fitting only: frozen sub-step rate, spencer 1/s, bouc-wen A)"),
    ("input_rate_limit_per_s", "input rate limit (input units/s): u_eff changes by at most this x dt per "
                               "step, after the lag; 0 = none"),
    ("reserved", "0"),
)
H = _slots("Header", tuple(n for n, _ in HEADER_FIELDS), 0)

#: the state slots every model has (the step function keeps them)
COMMON_STATE = (
    StateSlot("initialised", "zero", "0 on a fresh state, 1 after the first call"),
    StateSlot("x_prev", "x", "displacement of the previous call (m)"),
    StateSlot("v_prev", "v", "velocity of the previous call (m/s)"),
    StateSlot("u_eff", "u", "effective input after lag and rate limit"),
)
S = _slots("CommonState", tuple(s.name for s in COMMON_STATE), 0)

#: input dynamics, common to every model; in the header (H.INPUT_LAG_S, H.INPUT_RATE_LIMIT_PER_S)
INPUT_PARAMS = (
    ParamDecl("input_lag_s", "s", (1e-4, "1"), (0.5, "1"), (1e-3, "1"), True,
              "first-order lag of the input (0 = none)", fixed=0.0),
    ParamDecl("input_rate_limit_per_s", "U/s", (0.1, "u_rate"), (1e4, "u_rate"), (10.0, "u_rate"), True,
              "rate limit of the effective input (0 = none)", fixed=0.0),
)
INPUT_PARAM_NAMES = tuple(p.name for p in INPUT_PARAMS)
