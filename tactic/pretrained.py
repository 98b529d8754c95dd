"""``save_pretrained(dir)`` / ``from_pretrained(dir)`` for every model class (Hugging Face style).

A pretrained folder holds three files::

    DIR/
      config.json          {"class": "tactic.models.world_model.WorldModel", "format": 1,
                            "config": <the constructor's keywords>, "tactic_version": ...}
      model.safetensors    every parameter and persistent buffer (``state_dict``), no pickle
      README.md            a model card: what it is, sizes, configuration, how to load it

The configuration is the model's own: a LightningModule's saved hyper-parameters
(``self.hparams``), or the dataclass a plain module is built from (``config_class``). So
``cls.from_pretrained(dir)`` rebuilds the architecture with ``cls(**config)`` (or
``cls(config_class(**config))``) and loads the weights strictly; nothing is unpickled.

Examples:
    >>> import tempfile
    >>> from tactic.planners.collision import SelfCollisionNet
    >>> net = SelfCollisionNet()
    >>> d = net.save_pretrained(tempfile.mkdtemp())
    >>> sorted(p.name for p in d.iterdir())
    ['README.md', 'config.json', 'model.safetensors']
    >>> SelfCollisionNet.from_pretrained(d).config == net.config
    True
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import inspect
import json
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import torch

CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"
CARD_NAME = "README.md"
PRETRAINED_FORMAT = 1

M = TypeVar("M", bound="PretrainedMixin")


def _safetensors():
    try:
        import safetensors.torch as st
    except ImportError as e:
        raise ImportError(
            "save_pretrained / from_pretrained need safetensors: pip install safetensors"
        ) from e
    return st


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, torch.Tensor):
        return x.tolist()
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return _jsonable(dataclasses.asdict(x))
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    raise TypeError(f"configuration value {x!r} ({type(x).__name__}) is not JSON")


def _version() -> str | None:
    try:
        return importlib.metadata.version("tactic")
    except importlib.metadata.PackageNotFoundError:
        return None


class PretrainedMixin:
    """Adds ``save_pretrained`` / ``from_pretrained`` to a ``torch.nn.Module`` subclass.

    A class built from a dataclass (``Net(config)``) names it in ``config_class``; any other
    class is rebuilt from its keyword hyper-parameters (``self.hparams``, as Lightning saves
    them; keys starting with ``_`` are Lightning's own and dropped).
    """

    config_class: ClassVar[type | None] = None

    def pretrained_config(self) -> dict:
        """The JSON-able constructor configuration this model is rebuilt from."""
        if self.config_class is not None:
            return _jsonable(dataclasses.asdict(self.config))
        hp = getattr(self, "hparams", None)
        if hp is None:
            raise TypeError(
                f"{type(self).__name__} has neither hparams nor a config_class; it cannot "
                "be saved with save_pretrained"
            )
        # only the constructor's own keywords: Lightning also records the locals of an
        # enclosing __init__ when a module is built inside another's (the draft's teacher)
        params = inspect.signature(type(self).__init__).parameters
        if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
            hp = {k: v for k, v in dict(hp).items() if k in params}
        return _jsonable({k: v for k, v in dict(hp).items() if not str(k).startswith("_")})

    @classmethod
    def from_config(cls: type[M], config: dict) -> M:
        """A freshly initialised model of this class from :meth:`pretrained_config`'s dict."""
        if cls.config_class is not None:
            return cls(cls.config_class(**config))
        return cls(**config)

    def model_card(self, config: dict, extra: str | None = None) -> str:
        """The ``README.md`` text of a pretrained folder."""
        name = type(self).__name__
        n_params = sum(p.numel() for p in self.parameters())
        doc = (type(self).__doc__ or "").strip().splitlines()
        rows = "\n".join(f"| `{k}` | `{json.dumps(v)}` |" for k, v in sorted(config.items())
                         if len(json.dumps(v)) <= 120)  # fmt: skip
        return (
            f"---\nlibrary_name: tactic\ntags:\n- robotics\n- tactile\n- tactic\n---\n\n"
            f"# {name}\n\n{doc[0] if doc else ''}\n\n"
            f"- class: `{type(self).__module__}.{name}`\n"
            f"- parameters: {n_params:,}\n"
            f"- files: `{CONFIG_NAME}` (constructor configuration), `{WEIGHTS_NAME}` (weights)\n"
            f"- tactic version: {_version()}\n\n"
            f"## Load\n\n```python\nfrom {type(self).__module__} import {name}\n"
            f"model = {name}.from_pretrained(\"path/to/this/folder\")\n```\n\n"
            + (f"{extra.strip()}\n\n" if extra else "")
            + f"## Configuration\n\n| key | value |\n| --- | --- |\n{rows}\n"
        )

    def save_pretrained(self, directory: str | Path, card: str | None = None) -> Path:
        """Write ``config.json``, ``model.safetensors`` and ``README.md`` into ``directory``.

        Args:
            directory: created if missing; existing files of these names are replaced.
            card: extra markdown for the model card (training data, metrics, command).

        Returns:
            The directory.
        """
        st = _safetensors()
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        config = self.pretrained_config()
        # clone: tensors that share storage (tied or viewed) are refused by safetensors
        weights = {k: v.detach().cpu().contiguous().clone() for k, v in self.state_dict().items()}
        st.save_file(weights, str(d / WEIGHTS_NAME), metadata={"format": "pt"})
        head = {"class": f"{type(self).__module__}.{type(self).__qualname__}",
                "format": PRETRAINED_FORMAT, "tactic_version": _version()}  # fmt: skip
        (d / CONFIG_NAME).write_text(json.dumps({**head, "config": config}, indent=1))
        (d / CARD_NAME).write_text(self.model_card(config, card))
        return d

    @classmethod
    def from_pretrained(
        cls: type[M], directory: str | Path, map_location: str | torch.device = "cpu"
    ) -> M:
        """Rebuild a model saved by :meth:`save_pretrained` and load its weights (eval mode).

        Raises:
            FileNotFoundError: ``directory`` lacks ``config.json`` or ``model.safetensors``.
            ValueError: the folder holds another class or format, or weights that do not fit.
        """
        st = _safetensors()
        d = Path(directory).expanduser()
        for name in (CONFIG_NAME, WEIGHTS_NAME):
            if not (d / name).is_file():
                raise FileNotFoundError(
                    f"{d / name} not found: {d} is not a folder written by save_pretrained"
                )
        meta = json.loads((d / CONFIG_NAME).read_text())
        want = f"{cls.__module__}.{cls.__qualname__}"
        if meta.get("class") != want:
            raise ValueError(f"{d} holds a {meta.get('class')}, not a {want}")
        if meta.get("format") != PRETRAINED_FORMAT:
            raise ValueError(
                f"{d}: pretrained format {meta.get('format')!r}, this code reads "
                f"{PRETRAINED_FORMAT}"
            )
        model = cls.from_config(meta["config"])
        weights = st.load_file(str(d / WEIGHTS_NAME), device=str(map_location))
        try:
            model.load_state_dict(weights, strict=True)
        except RuntimeError as e:
            raise ValueError(f"{d}: the weights do not fit the configuration ({e})") from e
        return model.to(map_location).eval()
