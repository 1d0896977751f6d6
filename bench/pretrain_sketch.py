"""Make the doodle encoder that every index build starts from (services.retrieval.doodle_encoder).

    python -m bench.pretrain_sketch --doodles ../shared/data/quickdraw_other \\
        [--out services/retrieval/data/doodle_encoder.pt] [--epochs 12] [--holdout 0.1]

Trains sketch-cnn's network from random weights on Quick, Draw! doodles of words the retrieval is
never measured on (quickdraw_other: 319 words, none of quickdraw_dev's 26): its category head tells
the words apart, its instance head each doodle from the others, half of the doodles drawn with
about 30% of their strokes left out, under sketch-cnn's augmentation. A held-out share of every
word's doodles is kept out of training and its word nearest-neighbour accuracy (against the
training doodles' word means) printed, so a run shows whether the network learnt anything. Writes
the weights and their JSON sidecar (architecture, settings, data, attribution, accuracy).
--words / --per-word keep a few doodles for a quick run (tests).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from bench.queries import rasterize_strokes, read_quickdraw

PEN_WIDTH = 3  # as bench.queries.quickdraw_queries draws the evaluation doodles


def load_doodles(data_dir: Path, words: int | None = None, per_word: int | None = None) -> list[dict]:
    """The doodles of `data_dir` (the first `words` words, `per_word` doodles each, if given)."""
    out, count, names = [], {}, []
    for d in read_quickdraw(data_dir):
        w = d["word"]
        if w not in count:
            if words is not None and len(names) >= words:
                continue
            names.append(w)
            count[w] = 0
        if per_word is None or count[w] < per_word:
            count[w] += 1
            out.append(d)
    return out


def split_holdout(doodles: list[dict], share: float, seed: int) -> tuple[list, list]:
    """(train, held out): about `share` of each word's doodles held out (none if a word has < 3)."""
    rng = np.random.default_rng(seed)
    train, held = [], []
    by_word: dict = {}
    for d in doodles:
        by_word.setdefault(d["word"], []).append(d)
    for group in by_word.values():
        n = int(round(share * len(group))) if len(group) >= 3 else 0
        picked = set(rng.permutation(len(group))[:n].tolist())
        for i, d in enumerate(group):
            (held if i in picked else train).append(d)
    return train, held


def word_accuracy(cnn, train: list[dict], held: list[dict]) -> float | None:
    """Share of held-out doodles whose nearest word mean (training embeddings) is their word."""
    if not held:
        return None
    words = sorted({d["word"] for d in train})
    emb = cnn.encode_many([cnn.query_features(_image(d["drawing"])) for d in train])
    labels = np.array([words.index(d["word"]) for d in train])
    means = np.stack([emb[labels == i].mean(axis=0) for i in range(len(words))])
    q = cnn.encode_many([cnn.query_features(_image(d["drawing"])) for d in held])
    guess = np.argmax(q @ means.T, axis=1)
    return float(np.mean([words[g] == d["word"] for g, d in zip(guess, held, strict=True)]))


def _image(strokes) -> np.ndarray:
    return rasterize_strokes(strokes, width=PEN_WIDTH)


def pretrain(doodles: list[dict], cnn_kwargs: dict, seed: int = 0):
    """A SketchCnn(**cnn_kwargs, pretrained='none') pre-trained on `doodles`."""
    from services.retrieval.doodle_encoder import drop_strokes
    from services.retrieval.sketch_cnn import SketchCnn

    rng = np.random.default_rng(seed)
    cnn = SketchCnn(**{**cnn_kwargs, "pretrained": "none", "seed": seed})
    images = [_image(d["drawing"]) for d in doodles]
    variants = [_image(drop_strokes(d["drawing"], rng)) for d in doodles]
    cnn.pretrain(images, variants, [d["word"] for d in doodles])
    return cnn


def main(argv=None) -> int:
    from services.retrieval.doodle_encoder import ENCODER_FILE, save_encoder

    p = argparse.ArgumentParser(prog="python -m bench.pretrain_sketch", description=__doc__.split("\n\n")[0])
    p.add_argument("--doodles", type=Path, required=True, help="a folder of Quick, Draw! <word>.ndjson files")
    p.add_argument("--out", type=Path, default=ENCODER_FILE)
    p.add_argument("--epochs", type=int, default=12)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--instance-weight", type=float, default=0.5)
    p.add_argument("--holdout", type=float, default=0.1, help="share of each word's doodles kept out")
    p.add_argument("--words", type=int, default=None, help="only the first N words (quick runs)")
    p.add_argument("--per-word", type=int, default=None, help="only N doodles a word (quick runs)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    doodles = load_doodles(args.doodles, args.words, args.per_word)
    train, held = split_holdout(doodles, args.holdout, args.seed)
    kwargs = {"epochs": args.epochs, "lr": args.lr, "instance_weight": args.instance_weight, "doodle_share": 0.5}
    t0, c0 = time.perf_counter(), time.process_time()
    cnn = pretrain(train, kwargs, args.seed)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    accuracy = word_accuracy(cnn, train, held)
    words = sorted({d["word"] for d in doodles})
    provenance = {
        "command": "python -m bench.pretrain_sketch " + " ".join(sys.argv[1:] if argv is None else argv),
        "data": {"folder": args.doodles.name, "words": len(words), "doodles": len(train), "held_out": len(held)},
        "training": cnn.training_params(),
        "held_out_word_accuracy": None if accuracy is None else round(accuracy, 4),
        "train_s": round(wall, 1),
        "train_cpu_s": round(cpu, 1),
    }
    save_encoder(cnn.network, cnn.params(), args.out, provenance)
    print(
        f"{len(train)} doodles of {len(words)} words, {args.epochs} epochs: {wall:.0f} s ({cpu:.0f} CPU s); "
        f"held-out word accuracy {accuracy if accuracy is None else round(accuracy, 3)} ({len(held)} doodles); "
        f"wrote {args.out}",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
