"""A small convolutional network trained on the CPU from the database's own contour drawings.

No downloaded weights: training starts from the project's own doodle encoder (pretrained="doodles":
the network pre-trained on Quick, Draw! doodles of other words by bench.pretrain_sketch,
services.retrieval.doodle_encoder; "none": random weights), and `cloudsketch index build`
fine-tunes it on every rendered view of every model, labelled with the model's category and with
the model itself (two cosine-softmax heads on one embedding), under sketch-like augmentation
applied on the fly: a share of the drawings redrawn as doodles (services.retrieval.doodle_abstraction:
the outline, thin parts as single strokes), affine jitter, a smooth random warp (the wobble of a
hand), broken strokes, thicker and fainter pens. The embedding (L2-normalised) is the index
vector, so search is a cosine similarity as for every descriptor. The category head makes views of
one class close whatever the view, the instance head keeps models of a class apart.
Measured: strong on class-level ranking, weak on the exact model; the doodles in training took it
from NN 0.37 to 0.41 on Quick, Draw! doodles; galif-cnn pairs it with galif-bof (BENCHMARKS.md).

Input: the shared sketch normalisation (services.retrieval.sketch_norm) at norm_size, then an
area resize to input_size, strokes bright on black. PyTorch is needed to build and to search.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np

from .descriptor import LocalFeatureDescriptor, check_saved_params
from .doodle_abstraction import doodle_abstraction
from .sketch_norm import normalize_sketch

WEIGHTS_FILE = "sketch_cnn.pt"
PARAMS_FILE = "sketch_cnn_params.json"


def _torch():
    try:
        import torch
    except ImportError as exc:  # pragma: no cover - make setup installs it
        raise ImportError(
            "the sketch-cnn descriptor needs PyTorch (pip install torch; make setup installs "
            "it); use --descriptor galif-bof without it"
        ) from exc
    return torch


class SketchCnn(LocalFeatureDescriptor):
    name = "sketch-cnn"
    uses_labels = True  # fit_from_features gets each drawing's category and model

    def __init__(
        self,
        input_size: int = 64,
        norm_size: int = 128,
        margin: float = 0.05,
        stroke_width: int = 3,
        width: int = 32,
        embedding: int = 128,
        epochs: int = 3,  # from the doodle encoder; 6 from random weights matched it (BENCHMARKS.md)
        batch_size: int = 128,
        lr: float = 3e-3,
        instance_weight: float = 0.5,
        logit_scale: float = 16.0,
        doodle_share: float = 0.5,
        pretrained: str = "doodles",
        seed: int = 0,
    ):
        self.input_size, self.norm_size, self.margin = int(input_size), int(norm_size), float(margin)
        self.stroke_width, self.width, self.embedding = int(stroke_width), int(width), int(embedding)
        # Training-only settings: they shape the learnt weights, which are saved (not in params()).
        self.epochs, self.batch_size, self.lr = int(epochs), int(batch_size), float(lr)
        self.instance_weight, self.logit_scale, self.seed = float(instance_weight), float(logit_scale), int(seed)
        self.doodle_share = float(doodle_share)  # of the training drawings, redrawn as doodles
        # Where training starts: "doodles" the encoder pre-trained on people's doodles that ships
        # with the project (services.retrieval.doodle_encoder), "none" random weights, or a path.
        self.pretrained = str(pretrained)
        self.validate()
        self._net = None

    def validate(self) -> None:
        checks = [
            (
                self.input_size >= 16 and self.input_size % 16 == 0,
                f"input_size must be a multiple of 16, got {self.input_size}",
            ),
            (self.norm_size >= self.input_size, f"norm_size must be >= input_size, got {self.norm_size}"),
            (self.width >= 4 and self.embedding >= 8, "width must be >= 4 and embedding >= 8"),
            (self.epochs >= 1 and self.batch_size >= 2, "epochs must be >= 1 and batch_size >= 2"),
            (self.lr > 0 and self.logit_scale > 0, "lr and logit_scale must be > 0"),
            (0 <= self.instance_weight, f"instance_weight must be >= 0, got {self.instance_weight}"),
            (0 <= self.doodle_share <= 1, f"doodle_share must be in [0, 1], got {self.doodle_share}"),
            (self.pretrained != "", "pretrained must be 'doodles', 'none' or an encoder file's path"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"sketch-cnn: {message}")

    @property
    def dim(self) -> int:
        return self.embedding

    @property
    def fitted(self) -> bool:
        return self._net is not None

    @property
    def network(self):
        """The trained torch network (what services.retrieval.doodle_encoder saves)."""
        if not self.fitted:
            raise RuntimeError("sketch-cnn is not fitted: no network yet")
        return self._net

    def params(self) -> dict:
        return {
            "input_size": self.input_size,
            "norm_size": self.norm_size,
            "margin": self.margin,
            "stroke_width": self.stroke_width,
            "width": self.width,
            "embedding": self.embedding,
        }

    def training_params(self) -> dict:
        return {
            "epochs": self.epochs,
            "batch_size": self.batch_size,
            "lr": self.lr,
            "instance_weight": self.instance_weight,
            "logit_scale": self.logit_scale,
            "doodle_share": self.doodle_share,
            "pretrained": self.pretrained,
            "seed": self.seed,
        }

    # --- input -----------------------------------------------------------------------------
    def local_features(self, image: np.ndarray) -> np.ndarray:
        """(2, input_size^2) uint8, strokes bright: the normalised sketch, and the same drawn as a
        doodle (what training mixes in; the build keeps both, encoding uses the first)."""
        return np.stack([self._input(image), self._input(doodle_abstraction(image))])

    def _input(self, image: np.ndarray) -> np.ndarray:
        norm = normalize_sketch(
            image, size=self.norm_size, margin=self.margin, thin=True, stroke_width=self.stroke_width
        )
        return cv2.resize(255 - norm, (self.input_size, self.input_size), interpolation=cv2.INTER_AREA).reshape(-1)

    def _tensor(self, feature_arrays: Sequence[np.ndarray], row: int = 0):
        torch = _torch()
        x = np.stack([np.asarray(a, dtype=np.uint8).reshape(-1, self.input_size**2)[row] for a in feature_arrays])
        return torch.from_numpy(x.astype(np.float32) / 255.0).view(-1, 1, self.input_size, self.input_size)

    # --- training ----------------------------------------------------------------------------
    def fit(
        self,
        images: Iterable[np.ndarray],
        categories: Sequence[str] | None = None,
        model_ids: Sequence[str] | None = None,
    ) -> None:
        self.fit_from_features([self.local_features(img) for img in images], categories, model_ids)

    def fit_from_features(
        self,
        feature_arrays: Sequence[np.ndarray],
        categories: Sequence[str] | None = None,
        model_ids: Sequence[str] | None = None,
    ) -> None:
        _torch()  # the missing dependency named before any work
        n = len(feature_arrays)
        if categories is None or model_ids is None or len(categories) != n or len(model_ids) != n:
            raise ValueError(f"sketch-cnn: training needs a category and a model id per drawing ({n} drawings)")
        cat_names, cat = np.unique(np.asarray(categories), return_inverse=True)
        _, inst = np.unique(np.asarray(model_ids), return_inverse=True)
        if len(cat_names) < 2:
            raise ValueError("sketch-cnn: training needs drawings of at least 2 categories")
        start = None if self.pretrained == "none" else self.pretrained_net()
        doodles = self._tensor(feature_arrays, row=1) if self.doodle_share > 0 else None
        self._fit_tensors(self._tensor(feature_arrays), doodles, cat, inst, start)

    def pretrained_net(self):
        """A network of this architecture holding the pre-trained encoder `pretrained` names."""
        from .doodle_encoder import encoder_path, load_encoder

        _torch().manual_seed(self.seed)
        return load_encoder(_embedding_net(self), self.params(), encoder_path(self.pretrained))

    def pretrain(self, doodles: Sequence[np.ndarray], variants: Sequence[np.ndarray], words: Sequence[str]) -> None:
        """Train from scratch on people's doodles (bench.pretrain_sketch makes the shipped encoder
        this way): the category head tells the words apart, the instance head each doodle from the
        others; variants (the same doodles with strokes dropped) replace a doodle_share of them."""
        if not len(doodles) == len(variants) == len(words):
            raise ValueError("sketch-cnn: pretrain needs as many variants and words as doodles")
        _, word = np.unique(np.asarray(words), return_inverse=True)
        if word.max(initial=0) < 1:
            raise ValueError("sketch-cnn: pretrain needs doodles of at least 2 words")
        x = self._tensor([self._input(d) for d in doodles])
        v = self._tensor([self._input(d) for d in variants])
        self._fit_tensors(x, v, word, np.arange(len(doodles)), None)

    def _fit_tensors(self, x, doodles, cat: np.ndarray, inst: np.ndarray, start) -> None:
        torch = _torch()
        torch.manual_seed(self.seed)
        threads = torch.get_num_threads()
        torch.set_num_threads(max(1, os.cpu_count() or 1))
        try:
            net = _train(
                self,
                x,
                doodles,
                torch.from_numpy(cat),
                torch.from_numpy(inst),
                int(cat.max()) + 1,
                int(inst.max()) + 1,
                start,
            )
        finally:
            torch.set_num_threads(threads)
        self._net = net.eval()

    # --- encoding ------------------------------------------------------------------------------
    def encode_many(self, feature_arrays: Sequence[np.ndarray]) -> np.ndarray:
        if not self.fitted:
            raise RuntimeError("sketch-cnn is not fitted: call fit() or load() first")
        torch = _torch()
        x = self._tensor(feature_arrays)
        out = []
        with torch.inference_mode():
            for start in range(0, len(x), 512):
                out.append(torch.nn.functional.normalize(self._net(x[start : start + 512]), dim=1).numpy())
        return np.concatenate(out).astype(np.float32) if out else np.zeros((0, self.dim), np.float32)

    def query_features(self, image: np.ndarray) -> np.ndarray:
        """What encoding reads of a drawing (the first row of local_features, without the doodle)."""
        return self._input(image)[None]

    def compute(self, image: np.ndarray) -> np.ndarray:
        return self.encode_many([self.query_features(image)])[0]

    # --- persistence ----------------------------------------------------------------------------
    def save(self, directory: Path) -> list[str]:
        if not self.fitted:
            raise RuntimeError("sketch-cnn is not fitted: nothing to save")
        directory = Path(directory)
        _torch().save(self._net.state_dict(), directory / WEIGHTS_FILE)
        state = {"name": self.name, "params": self.params(), "training": self.training_params()}
        (directory / PARAMS_FILE).write_text(json.dumps(state, indent=2, sort_keys=True))
        return [WEIGHTS_FILE, PARAMS_FILE]

    def load(self, directory: Path) -> None:
        torch = _torch()
        directory = Path(directory)
        check_saved_params(self, directory, PARAMS_FILE)
        net = _embedding_net(self)
        net.load_state_dict(torch.load(directory / WEIGHTS_FILE, map_location="cpu", weights_only=True))
        self._net = net.eval()


# --- the network and its training ---------------------------------------------------------------
def _embedding_net(d: SketchCnn):
    """Four stride-2 conv blocks (w, 2w, 4w, 8w channels), a 3x3 conv at the end, global average
    pooling and a linear embedding: about 1.2M weights at width 32, 0.4 GFLOP per 128 drawings."""
    nn = _torch().nn

    def block(i, o, stride):
        return [nn.Conv2d(i, o, 3, stride=stride, padding=1, bias=False), nn.BatchNorm2d(o), nn.ReLU(inplace=True)]

    w = d.width
    layers = (
        block(1, w, 2) + block(w, 2 * w, 2) + block(2 * w, 4 * w, 2) + block(4 * w, 8 * w, 2) + block(8 * w, 8 * w, 1)
    )
    return nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(8 * w, d.embedding))


def _train(d: SketchCnn, x, doodles, cat, inst, n_cat: int, n_inst: int, net=None):
    """x: the drawings (N, 1, S, S); doodles: the same as doodles, or None (doodle_share 0);
    net: where training starts (None: random weights)."""
    torch = _torch()
    f = torch.nn.functional
    net = _embedding_net(d) if net is None else net
    heads = torch.nn.ParameterList(
        [
            torch.nn.Parameter(torch.randn(n_cat, d.embedding) * 0.01),
            torch.nn.Parameter(torch.randn(n_inst, d.embedding) * 0.01),
        ]
    )
    params = list(net.parameters()) + list(heads.parameters())
    steps = d.epochs * math.ceil(len(x) / d.batch_size)
    opt = torch.optim.AdamW(params, lr=d.lr, weight_decay=5e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=d.lr, total_steps=steps, pct_start=0.15)
    gen = torch.Generator().manual_seed(d.seed)
    net.train()
    for _ in range(d.epochs):
        order = torch.randperm(len(x), generator=gen)
        for start in range(0, len(x), d.batch_size):
            idx = order[start : start + d.batch_size]
            if len(idx) < 2:  # BatchNorm needs two samples
                continue
            batch = x[idx]
            if doodles is not None:
                swap = torch.rand(len(idx), generator=gen) < d.doodle_share
                batch = torch.where(swap[:, None, None, None], doodles[idx], batch)
            emb = f.normalize(net(augment(batch, gen)), dim=1)
            loss = sum(
                weight * f.cross_entropy(d.logit_scale * emb @ f.normalize(h, dim=1).T, y, label_smoothing=0.1)
                for h, y, weight in ((heads[0], cat[idx], 1.0), (heads[1], inst[idx], d.instance_weight))
                if weight > 0
            )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
    return net


def augment(x, gen):
    """Sketch-like variation of a batch (B, 1, S, S) in [0, 1]: affine jitter (turn +-10 degrees,
    scale 0.8-1.15, aspect +-10%, shift +-8%) and a smooth random warp of about 2 px in one
    resampling, then broken strokes (a random 20% of coarse cells blanked), and a thicker (30%)
    or fainter (20%) pen."""
    torch = _torch()
    f = torch.nn.functional
    b, _, s, _ = x.shape

    def uniform(lo, hi, *shape):
        return lo + (hi - lo) * torch.rand(*shape, generator=gen)

    angle = torch.deg2rad(uniform(-10, 10, b))
    scale = uniform(0.8, 1.15, b)
    aspect = uniform(0.9, 1.1, b)
    theta = torch.zeros(b, 2, 3)
    theta[:, 0, 0] = torch.cos(angle) / (scale * aspect)
    theta[:, 0, 1] = -torch.sin(angle) / scale
    theta[:, 1, 0] = torch.sin(angle) / scale
    theta[:, 1, 1] = torch.cos(angle) * aspect / scale
    theta[:, :, 2] = uniform(-0.08, 0.08, b, 2)
    grid = f.affine_grid(theta, (b, 1, s, s), align_corners=False)
    warp = f.interpolate(uniform(-1, 1, b, 2, 4, 4), size=(s, s), mode="bicubic", align_corners=False)
    grid = grid + warp.permute(0, 2, 3, 1) * (4.0 / s)  # about 2 px
    out = f.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    cells = f.interpolate((torch.rand(b, 1, s // 8, s // 8, generator=gen) > 0.2).float(), size=(s, s), mode="nearest")
    out = out * cells
    pen = torch.rand(b, 1, 1, 1, generator=gen)
    thick = f.max_pool2d(out, 3, stride=1, padding=1)
    out = torch.where(pen < 0.3, thick, torch.where(pen > 0.8, out * 0.6, out))
    return out.clamp(0, 1)
