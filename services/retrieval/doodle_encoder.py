"""sketch-cnn's network pre-trained on people's doodles: the starting point of every index build.

A network trained on the database's rendered views alone learns what a renderer draws; people
draw otherwise (an outline, a leg as one stroke, wobbly, parts left out). So the project ships a
network first trained to tell apart 319 words of Quick, Draw! doodles (none of them a word the
retrieval is measured on) and to tell each doodle from the others with a share of its strokes
dropped; the index build then fine-tunes it on the database's drawings and their doodle
abstractions (SketchCnn pretrained="doodles"). The file is made by `python -m bench.pretrain_sketch`
(README: "The doodle encoder"); the doodles are Google's Quick, Draw! data, CC BY 4.0.

The file: the network's weights (float16, about 2 MB) and, beside it, a JSON sidecar with the
architecture they fit (SketchCnn.params()), how they were trained and the data's attribution.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

ENCODER_FILE = Path(__file__).parent / "data" / "doodle_encoder.pt"
ATTRIBUTION = (
    "Trained on doodles from the Quick, Draw! data set by Google (https://quickdraw.withgoogle.com/data), "
    "licensed CC BY 4.0 (https://creativecommons.org/licenses/by/4.0/)."
)


def sidecar(path: Path) -> Path:
    return Path(path).with_suffix(".json")


def encoder_path(pretrained: str) -> Path:
    """The encoder file SketchCnn's `pretrained` names: "doodles" the shipped one, else a path."""
    return ENCODER_FILE if pretrained == "doodles" else Path(pretrained)


def save_encoder(net, params: dict, path: Path, provenance: dict) -> None:
    torch = _torch()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in net.state_dict().items()}
    torch.save(state, path)
    info = {"params": params, "attribution": ATTRIBUTION, **provenance}
    sidecar(path).write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")


def load_encoder(net, params: dict, path: Path):
    """Load the encoder at `path` into `net` (a fresh sketch-cnn network of `params`); refuses a
    file made for another architecture, naming the settings that differ."""
    torch = _torch()
    path = Path(path)
    if not path.is_file() or not sidecar(path).is_file():
        raise FileNotFoundError(f"sketch-cnn: no pre-trained encoder at {path} (and {sidecar(path).name})")
    saved = json.loads(sidecar(path).read_text())["params"]
    differ = {k: (saved.get(k), v) for k, v in params.items() if saved.get(k) != v}
    if differ:
        detail = ", ".join(f"{k} {a} (encoder) vs {b}" for k, (a, b) in sorted(differ.items()))
        raise ValueError(
            f"sketch-cnn: the pre-trained encoder {path.name} does not fit ({detail}); "
            "use pretrained='none' or an encoder trained with these settings"
        )
    state = torch.load(path, map_location="cpu", weights_only=True)
    net.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()})
    return net


def drop_strokes(strokes: list, rng: np.random.Generator, share: float = 0.3) -> list:
    """The doodle with about `share` of its strokes left out (the longest always kept)."""
    if len(strokes) < 2:
        return strokes
    longest = int(np.argmax([len(s[0]) for s in strokes]))
    keep = rng.random(len(strokes)) >= share
    keep[longest] = True
    return [s for s, k in zip(strokes, keep, strict=True) if k]


def _torch():
    from .sketch_cnn import _torch

    return _torch()
