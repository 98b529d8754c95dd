"""Board channels -> taxels of a skin layout, read from a JSON file (data, not code).

The shipped file ``data/kinova22_wiring.json`` wires the four Feather M0 boards of the
``kinova-22`` skin: board 0 = upper arm (taxels 0-5), 1 = forearm (6-11), 2 = wrist 1
(12-16), 3 = wrist 2 (17-21); ``channels[i]`` is the taxel on analog input ``A<i>`` and
``null`` an unconnected input.

Examples:
    >>> w = load_wiring()
    >>> w.n_taxels, w.boards, w.taxels_of(2)
    (22, (0, 1, 2, 3), (12, 13, 14, 15, 16, -1))
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

DATA_DIR = Path(__file__).parent / "data"
DEFAULT_WIRING = DATA_DIR / "kinova22_wiring.json"


@dataclass(frozen=True)
class Wiring:
    """Which taxel each board channel carries.

    Attributes:
        skin: the taxel layout's name (``tactic.robots.SKIN_LAYOUTS``).
        robot: the robot's name.
        n_channels: raw channels per packet.
        channels: board id -> (n_channels,) taxel index per channel, -1 where unconnected.
        mounts: board id -> mount name (the layout's ``group``).
        path: the file it was read from.
    """

    skin: str
    robot: str
    n_channels: int
    channels: dict[int, tuple[int, ...]]
    mounts: dict[int, str]
    path: str = ""

    @property
    def boards(self) -> tuple[int, ...]:
        return tuple(sorted(self.channels))

    @property
    def n_taxels(self) -> int:
        return sum(t >= 0 for ch in self.channels.values() for t in ch)

    def taxels_of(self, board: int) -> tuple[int, ...]:
        return self.channels[board]

    def channel_of(self, taxel: int) -> tuple[int, int]:
        """``(board, channel)`` wired to ``taxel``."""
        for b, ch in self.channels.items():
            if taxel in ch:
                return b, ch.index(taxel)
        raise KeyError(f"taxel {taxel} is not wired in {self.path or 'the wiring'}")

    def check_layout(self, groups: tuple[str, ...]) -> None:
        """Check against a layout's per-taxel mount names (``TaxelLayout.groups``): the same
        taxel count, and every taxel on the board of its own mount.

        Raises:
            ValueError: naming the first disagreement.
        """
        if self.n_taxels != len(groups):
            raise ValueError(
                f"{self.path}: wires {self.n_taxels} taxels, the {self.skin!r} layout has "
                f"{len(groups)}"
            )
        for b, ch in self.channels.items():
            for c, t in enumerate(ch):
                if t >= 0 and groups[t] != self.mounts[b]:
                    raise ValueError(
                        f"{self.path}: board {b} ({self.mounts[b]}) channel {c} carries taxel "
                        f"{t}, which the layout puts on {groups[t]}"
                    )


def load_wiring(path: str | Path | None = None) -> Wiring:
    """Read a wiring file (default: the shipped ``kinova-22`` one) and check it.

    Raises:
        ValueError: a taxel wired twice or missing, indices not 0..N-1, or a board's channel
            count that disagrees with ``n_channels``.
    """
    path = Path(path) if path is not None else DEFAULT_WIRING
    spec = json.loads(path.read_text())
    n_ch = int(spec["n_channels"])
    channels, mounts = {}, {}
    for row in spec["boards"]:
        b = int(row["board"])
        if b in channels:
            raise ValueError(f"{path}: board {b} listed twice")
        ch = tuple(-1 if t is None else int(t) for t in row["channels"])
        if len(ch) != n_ch:
            raise ValueError(f"{path}: board {b} lists {len(ch)} channels, n_channels={n_ch}")
        channels[b], mounts[b] = ch, str(row["mount"])
    wired = sorted(t for ch in channels.values() for t in ch if t >= 0)
    if wired != list(range(len(wired))):
        raise ValueError(f"{path}: the wired taxels must be 0..N-1, each once; got {wired}")
    return Wiring(spec["skin"], spec["robot"], n_ch, channels, mounts, str(path))


__all__ = ["DEFAULT_WIRING", "Wiring", "load_wiring"]
