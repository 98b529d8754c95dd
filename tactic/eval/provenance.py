"""What determines an evaluation episode, recorded with it so a resumed run cannot mix settings.

``tactic eval`` resumes: an episode whose record exists in ``--out`` is not rerun. That is
only right if the record was produced by the same settings. Each record therefore carries
its *provenance*: the task, the controller, the seed, the episode cap, the environment
options, the SHA-256 of every checkpoint file the controller may load, the package version
and a hash of the package's source. A finished record whose provenance differs from the
rerun's is stale; :func:`differences` says what differs.

Examples:
    >>> a = {"task": "maze", "max_steps": 30, "checkpoints": {"draft": "ab12"}}
    >>> b = {"task": "maze", "max_steps": 40, "checkpoints": {"draft": "cd34"}}
    >>> differences(a, b)
    ['max_steps 30 -> 40', 'checkpoint draft sha256 ab12 -> cd34']
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import tactic

# the options of a learned controller that declares no roles of its own and their shipped
# roles (tactic.checkpoints.SHIPPED); the TACTIC variants declare theirs (checkpoint_roles)
LEARNED_ROLES = {
    "world_model": ("world_model", "world_model_notac", "world_model_notacnomask"),
    "draft": ("draft",),
    "value": ("value", "value_notac", "value_notacnomask"),
}

# fields compared between a record and a rerun, in the order differences are reported
COMPARED = ("task", "controller", "seed", "max_steps", "env_options", "overrides",
            "checkpoints", "tactic_version", "source_sha256")  # fmt: skip
# fields older records lack, and the value they stood for
DEFAULTS = {"overrides": {}}


@functools.lru_cache(maxsize=64)
def _sha256_cached(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (cached per path, size and modification time)."""
    p = Path(path).resolve()
    st = p.stat()
    return _sha256_cached(str(p), st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=1)
def source_sha256() -> str:
    """Hex SHA-256 over the ``tactic`` package's Python sources (relative path + bytes).

    The package version alone does not change while the code is being developed; this hash
    does, with any edit to the installed or checked-out code.
    """
    root = Path(tactic.__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        if "__pycache__" in p.parts:
            continue
        h.update(p.relative_to(root).as_posix().encode() + b"\0")
        h.update(p.read_bytes() + b"\0")
    return h.hexdigest()


def checkpoint_files(
    learned: bool,
    checkpoints: dict[str, str],
    robot: str,
    group: str | None = None,
    roles: dict | None = None,
) -> dict[str, Path]:
    """The checkpoint files a controller may load: role -> file.

    Args:
        learned: whether the controller is a learned (world-model) variant.
        robot: the task's robot (its self-collision classifier is shipped per robot).
        group: the task's checkpoint subfolder (``TaskSpec.checkpoints``).
        checkpoints: the explicit files (``world_model``, ``draft``, ``value``,
            ``self_collision``) given to ``make_controller``.
        roles: option -> shipped roles of a controller that declares its own (registry
            metadata ``checkpoint_roles``, e.g. a baseline's checkpoint); replaces
            :data:`LEARNED_ROLES`.

    An explicit file stands for its option; otherwise every shipped file of the option's
    roles that is found (:func:`tactic.checkpoints.resolve_checkpoint`) is listed, so a
    change to any of them makes the episodes stale. A learned controller without declared roles
    lists every shipped world model and value (conservative); the TACTIC variants declare the
    roles they load (``tactic-notac``: its world model and its value).
    """
    from tactic.checkpoints import SHIPPED, resolve_checkpoint
    from tactic.planners.collision import checkpoint_role

    files: dict[str, Path] = {}
    options = dict(roles) if roles is not None else dict(LEARNED_ROLES) if learned else {}
    options["self_collision"] = (checkpoint_role(robot),)
    for option, roles in options.items():
        if checkpoints.get(option) is not None:
            files[option] = Path(checkpoints[option])
            continue
        for role in roles:
            p = (
                resolve_checkpoint(None, role, required=False, group=group)
                if role in SHIPPED
                else None
            )
            if p is not None:
                files[role] = p
    return files


def episode_provenance(
    task: str,
    controller: str,
    seed: int,
    max_steps: int,
    env_options: dict | None = None,
    checkpoint_hashes: dict[str, str] | None = None,
    overrides: tuple = (),
) -> dict:
    """The provenance record of one episode (JSON-ready).

    Args:
        task: registered task name.
        controller: registered controller name.
        seed: the episode's seed.
        max_steps: the episode cap in control steps actually used.
        env_options: other options given to the task's constructor.
        checkpoint_hashes: role -> SHA-256 of each checkpoint file (see
            :func:`checkpoint_files`, :func:`sha256_file`).
        overrides: planner settings ``(("hybrid.w_goal", 5.0), ...)`` the controller was built
            with (:mod:`tactic.planners.overrides`).
    """
    return {
        "task": task,
        "controller": controller,
        "seed": int(seed),
        "max_steps": int(max_steps),
        "env_options": dict(sorted((env_options or {}).items())),
        "overrides": dict(sorted(overrides)),
        "checkpoints": dict(sorted((checkpoint_hashes or {}).items())),
        "tactic_version": tactic.__version__,
        "source_sha256": source_sha256(),
    }


def differences(recorded: dict | None, expected: dict) -> list[str]:
    """What differs between a record's provenance and a rerun's, one phrase per field.

    A record without provenance (written by an older ``tactic``) differs in everything.
    """
    if not isinstance(recorded, dict):
        return ["recorded without provenance (an older tactic eval)"]
    out = []
    for k in COMPARED:
        a, b = recorded.get(k, DEFAULTS.get(k)), expected.get(k, DEFAULTS.get(k))
        if a == b:
            continue
        if k == "checkpoints" and isinstance(a, dict) and isinstance(b, dict):
            for role in sorted(set(a) | set(b)):
                if a.get(role) != b.get(role):
                    out.append(
                        f"checkpoint {role} sha256 {_short(a.get(role))} -> {_short(b.get(role))}"
                    )
        elif k == "source_sha256":
            out.append(f"tactic source {_short(a)} -> {_short(b)}")
        else:
            out.append(f"{k} {a} -> {b}")
    return out


def _short(h: str | None) -> str:
    return "none" if h is None else h[:12]
