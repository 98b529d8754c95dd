"""Planner settings from the command line: ``--set hybrid.w_goal=5 --set mppi.n_particles=200``.

A controller's configurations (:class:`~tactic.planners.mppi.MPPIConfig` as ``mppi``,
:class:`~tactic.planners.costs.KinematicCostConfig` as ``cost``,
:class:`~tactic.planners.hybrid.HybridConfig` as ``hybrid``) can be changed field by field,
nested fields by dots (``mppi.shaping.sigma_null``). Values are parsed by the field's type
(``true``/``false`` for booleans). The task's own limits (the control period, F_safe, f_min)
are not settings of the planner: they come from the task (``make(task, f_safe=...)``) and
setting them here is an error, so a run cannot silently use other limits than its metrics.

A task's tuned settings (``TaskSpec.planner``, the same pairs) are where every controller
built for it starts (:func:`~tactic.planners.controller.make_controller`); ``--set`` goes on
top (:func:`merged`) and an episode's provenance records the settings in effect.

Overrides travel as a sorted tuple of ``("section.field", value)`` pairs (hashable, JSON-ready:
an episode's provenance records them) and become ``make_controller`` keywords with
:func:`override_options`.

Examples:
    >>> o = parse_overrides(["hybrid.w_goal=5", "mppi.n_particles=64"])
    >>> o
    (('hybrid.w_goal', 5.0), ('mppi.n_particles', 64))
    >>> override_options(o)["hybrid"].w_goal
    5.0
    >>> parse_overrides(["mppi.dt=0.01"])
    Traceback (most recent call last):
    ...
    ValueError: mppi.dt is the task's: set it on the task (make(name, ...))
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Iterable
from typing import Any

Overrides = tuple[tuple[str, Any], ...]


def sections() -> dict[str, type]:
    """Option name of ``make_controller`` -> its configuration class."""
    from tactic.planners.costs import KinematicCostConfig
    from tactic.planners.hybrid import HybridConfig
    from tactic.planners.mppi import MPPIConfig

    return {"mppi": MPPIConfig, "cost": KinematicCostConfig, "hybrid": HybridConfig}


# fields the task sets (tactic.planners.controller._setup overwrites them from the TaskSpec)
TASK_OWNED = frozenset(
    {"mppi.dt", "mppi.shaping.f_safe", "mppi.shaping.f_min", "cost.f_safe", "cost.f_min"}
)
# fields a variant fixes (TACTIC-L is use_kinematics=False, NoQP is use_qp=False, ...)
VARIANT_OWNED = frozenset(
    {"hybrid.use_kinematics", "mppi.shaping.use_shaping", "mppi.shaping.use_qp"}
)


def _parse_value(text: str, tp: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    if origin is typing.Union or str(origin) == "<class 'types.UnionType'>":
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if text.lower() in ("none", "null"):
            return None
        tp = args[0] if len(args) == 1 else str
    if tp is bool:
        low = text.lower()
        if low in ("true", "1", "yes", "on"):
            return True
        if low in ("false", "0", "no", "off"):
            return False
        raise ValueError(f"{key}={text}: expected true or false")
    if tp in (int, float):
        try:
            return tp(text)
        except ValueError:
            raise ValueError(f"{key}={text}: expected {tp.__name__}") from None
    if tp is str:
        return text
    raise ValueError(f"{key}: a field of type {tp} cannot be set from the command line")


def _field_type(cls: type, path: list[str], key: str) -> Any:
    for i, name in enumerate(path):
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if name not in fields:
            raise ValueError(
                f"unknown setting {key!r}: {cls.__name__} has no field {name!r} "
                f"(fields: {', '.join(sorted(fields))})"
            )
        tp = typing.get_type_hints(cls)[name]
        if i < len(path) - 1:
            if not dataclasses.is_dataclass(tp):
                raise ValueError(f"unknown setting {key!r}: {name!r} has no fields")
            cls = tp
        elif dataclasses.is_dataclass(tp):
            raise ValueError(f"{key} is a group of settings: set one of its fields")
    return tp


def parse_overrides(items: Iterable[str]) -> Overrides:
    """``["section.field=value", ...]`` -> sorted, typed ``(("section.field", value), ...)``.

    Raises:
        ValueError: a malformed item, an unknown section or field, a value of the wrong type,
            a field the task or the variant owns, or one field set twice.
    """
    known = sections()
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set {item!r}: expected SECTION.FIELD=VALUE, e.g. hybrid.w_goal=5")
        section, *path = key.split(".")
        if section not in known:
            raise ValueError(f"--set {item!r}: unknown section {section!r}; known: {sorted(known)}")
        if not path:
            raise ValueError(f"--set {item!r}: name a field, e.g. {section}.<field>=VALUE")
        if key in TASK_OWNED:
            raise ValueError(f"{key} is the task's: set it on the task (make(name, ...))")
        if key in VARIANT_OWNED:
            raise ValueError(f"{key} is fixed by the controller variant: choose the variant")
        if key in out:
            raise ValueError(f"{key} is set twice")
        out[key] = _parse_value(text.strip(), _field_type(known[section], path, key), key)
    return tuple(sorted(out.items()))


def _replace(obj: Any, path: list[str], value: Any) -> Any:
    if len(path) == 1:
        return dataclasses.replace(obj, **{path[0]: value})
    inner = _replace(getattr(obj, path[0]), path[1:], value)
    return dataclasses.replace(obj, **{path[0]: inner})


def override_options(overrides: Overrides) -> dict[str, Any]:
    """The ``make_controller`` keywords of ``overrides``: a configuration per section set,
    its defaults changed by the given fields (sections not set are left out)."""
    known = sections()
    opts: dict[str, Any] = {}
    for key, value in overrides:
        section, *path = key.split(".")
        opts[section] = _replace(opts.get(section) or known[section](), path, value)
    return opts


def merged(base: Overrides, top: Overrides) -> Overrides:
    """``base`` with ``top``'s fields set on it (a task's tuned settings, then ``--set``)."""
    return tuple(sorted({**dict(base), **dict(top)}.items()))


def applicable(controller: str, overrides: Overrides) -> Overrides:
    """The part of ``overrides`` whose sections ``controller`` takes (TACTIC-K takes no
    ``hybrid``): a run of several controllers applies each setting where it means something."""
    from tactic.planners.controller import CONTROLLERS

    accepted = CONTROLLERS.entry(controller).accepted()
    return tuple((k, v) for k, v in overrides if accepted is None or k.split(".")[0] in accepted)
