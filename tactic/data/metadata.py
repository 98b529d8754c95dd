"""The ``metadata.json`` of a dataset: task, robot, taxel layout, camera, control, row keys,
collection configuration and package versions (see :mod:`tactic.data.storage`)."""

from __future__ import annotations

import platform
import time
from dataclasses import asdict
from pathlib import Path

from tactic.data.presets import CollectConfig
from tactic.data.storage import row_spec


def _versions() -> dict:
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for pkg in ("tactic", "torch", "torchrl", "tensordict", "mujoco", "numpy", "lightning"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def dataset_metadata(cfg: CollectConfig) -> dict:
    """The ``metadata.json`` of a dataset collected with ``cfg`` (builds one env to read it)."""
    import hashlib
    import json

    from tactic.envs import make

    env = make(cfg.task, seed=cfg.seed, images=cfg.images, image_size=cfg.image_size)
    td = env.reset()
    from tactic.data.collect import rows_to_episode

    episode = rows_to_episode([td], [], cfg.images)
    layout = env.robot.layout
    layout_bytes = Path(layout.path).read_bytes()
    camera = None
    if env.camera is not None:
        camera = {
            "K": env.camera.K,
            "T_base_cam": env.camera.extrinsic(env.data),
            "height": env.camera.height,
            "width": env.camera.width,
            "fovy_deg": float(env.model.cam_fovy[env.ix.camera]),
            "depth": "metres along the optical axis, 0 where nothing was hit",
        }
    meta = {
        "format_version": 1,
        "task": cfg.task,
        "robot": {
            "name": env.robot.name,
            "n_dof": env.robot.n_dof,
            "n_taxels": env.robot.n_taxels,
            "skin": layout.name,
            "joint_names": list(env.robot.joint_names),
            "q_min": env.robot.q_min,
            "q_max": env.robot.q_max,
            "qd_max": env.robot.qd_max,
        },
        "taxel_layout": {
            "name": layout.name,
            "file": f"tactic/robots/data/{Path(layout.path).name}",
            "sha256": hashlib.sha256(layout_bytes).hexdigest(),
            "content": json.loads(layout_bytes),
        },
        "camera": camera,
        "control": {
            "dt_s": env.cfg.control_dt,
            "rate_hz": 1.0 / env.cfg.control_dt,
            "physics_dt_s": float(env.model.opt.timestep),
            "f_safe_N": env.cfg.f_safe,
            "action": "commanded joint velocity, rad/s, applied after the row's observation",
        },
        "image_size": [cfg.image_size, cfg.image_size] if cfg.images else None,
        "images": cfg.images,
        "row_keys": row_spec(episode),
        "env_config": asdict(env.cfg),
        "collection": asdict(cfg),
        "fingerprint": cfg.fingerprint(),
        "seed": cfg.seed,
        "versions": _versions(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    env.close()
    return meta
