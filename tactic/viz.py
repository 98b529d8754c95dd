"""Pictures of what the controller sees and of the task: observation panels, task pictures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tensordict import TensorDictBase

from tactic import keys


def _plt():
    import matplotlib

    matplotlib.use("Agg")  # files only; no display on robots' compute boxes
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, dpi: int | None = 110) -> Path:
    """Lay out, write (creating the folder) and close a matplotlib figure; returns the path.

    The file is written to a temporary name and renamed, so a killed run leaves no torn image.
    """
    from tactic.eval.files import atomic_path

    path = Path(path)
    try:
        fig.tight_layout()
        with atomic_path(path, keep_suffix=True) as tmp:  # matplotlib picks the format by suffix
            fig.savefig(tmp, dpi=dpi)
    finally:
        _plt().close(fig)
    return path


def observation_panel(
    td: TensorDictBase,
    out: str | Path,
    f_safe: float | None = None,
    title: str | None = None,
    groups: tuple[str, ...] | None = None,
) -> Path:
    """Write RGB, depth, segmentation, proximity mask and a taxel-force bar chart to ``out``.

    Args:
        td: an observation TensorDict holding the image keys of :mod:`tactic.keys`.
        out: image path (png, pdf, ...).
        f_safe: draw the safe-force line on the force chart when given (N).
        title: figure title.
        groups: mount name per taxel, used to colour the bars.
    """
    plt = _plt()
    _check_images(td)
    fig, ax = plt.subplots(1, 5, figsize=(17, 3.6), gridspec_kw={"width_ratios": [1, 1, 1, 1, 1.6]})
    _draw_observation(fig, ax, td, f_safe, groups)
    if title:
        fig.suptitle(title)
    return save_figure(fig, out)


def task_picture(
    view: np.ndarray,
    td: TensorDictBase,
    out: str | Path,
    f_safe: float | None = None,
    title: str | None = None,
    groups: tuple[str, ...] | None = None,
) -> Path:
    """The task as a person sees it above what the controller sees, written to ``out``.

    Args:
        view: third-person image (H, W, 3) uint8 (:class:`tactic.envs.view.ThirdPersonView`).
        td: the observation of the same state, with the image keys of :mod:`tactic.keys`.
        out, f_safe, title, groups: as for :func:`observation_panel`.
    """
    plt = _plt()
    _check_images(td)
    h, w = view.shape[:2]
    fig = plt.figure(figsize=(17, 3.6 + 17 * h / w))
    gs = fig.add_gridspec(2, 5, height_ratios=[17 * h / w, 3.6], width_ratios=[1, 1, 1, 1, 1.6])
    top = fig.add_subplot(gs[0, :])
    top.imshow(view)
    top.set_axis_off()
    top.set_title("the scene (pads coloured by force: yellow at f_min, red at F_safe, magenta "
                  "above; orange: contact on an uncovered link; green: goal)")  # fmt: skip
    ax = [fig.add_subplot(gs[1, k]) for k in range(5)]
    _draw_observation(fig, ax, td, f_safe, groups)
    if title:
        fig.suptitle(title)
    return save_figure(fig, out)


def _check_images(td: TensorDictBase) -> None:
    missing = [k for k in (keys.RGB, keys.DEPTH, keys.SEGMENTATION, keys.PROXIMITY) if k not in td]
    if missing:
        raise KeyError(f"observation lacks image keys {missing}; create the env with images=True")


def _draw_observation(fig, ax, td: TensorDictBase, f_safe, groups) -> None:
    """RGB, depth, segmentation, mask and taxel-force bars into five axes ``ax``."""
    plt = _plt()
    rgb = td.get(keys.RGB).cpu().numpy()
    depth = td.get(keys.DEPTH).cpu().numpy()
    seg = td.get(keys.SEGMENTATION).cpu().numpy()
    prox = td.get(keys.PROXIMITY).cpu().numpy()
    forces = td.get(keys.TACTILE).cpu().numpy()
    ax[0].imshow(rgb)
    ax[0].set_title("RGB")
    valid = depth > 0
    im = ax[1].imshow(np.where(valid, depth, np.nan), cmap="viridis")
    ax[1].set_title("depth (m)")
    fig.colorbar(im, ax=ax[1], fraction=0.046)
    cmap = plt.get_cmap("tab10", 3)
    ax[2].imshow(seg, cmap=cmap, vmin=-0.5, vmax=2.5, interpolation="nearest")
    ax[2].set_title("segmentation: bg / robot / object")
    im = ax[3].imshow(prox, cmap="magma", vmin=0, vmax=1)
    ax[3].set_title("proximity mask")
    fig.colorbar(im, ax=ax[3], fraction=0.046)
    for a in ax[:4]:
        a.set_xticks([])
        a.set_yticks([])
    idx = np.arange(len(forces))
    colors = None
    if groups is not None:
        names = list(dict.fromkeys(groups))
        palette = plt.get_cmap("Set2", len(names))
        colors = [palette(names.index(g)) for g in groups]
    ax[4].bar(idx, forces, color=colors)
    if f_safe is not None:
        ax[4].axhline(f_safe, color="r", ls="--", lw=1, label=f"F_safe = {f_safe:g} N")
        ax[4].legend(loc="upper right")
    ax[4].set_xlabel("taxel (base -> hand)")
    ax[4].set_ylabel("normal force (N)")
    ax[4].set_title("taxel forces")
    if len(forces) <= 40:  # one tick per taxel while they stay readable
        ax[4].set_xticks(idx)
    ax[4].tick_params(axis="x", labelsize=7)
    ax[4].set_ylim(0, max(1.0, float(forces.max()) * 1.2, (f_safe or 0) * 1.1))
