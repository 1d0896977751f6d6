"""`cloudsketch index calibrate`: measure from people's sketches how to search each category.

    cloudsketch index calibrate --index DIR --sketches DIR [--dry-run]

--sketches holds people's sketches by category: <Category>/<name>.png (or .jpg), the category
names as in the index. The chosen category turns and offsets (services.retrieval.category_calibration)
are written into the index, which every search then uses; a running retrieval service sees them
when it next loads the index. Prints one JSON object: the turns, the offsets and how many sketches
found their category first before and after.
"""
from __future__ import annotations

import json
from pathlib import Path

SKETCH_SUFFIXES = (".png", ".jpg", ".jpeg")


def read_sketches(directory: Path) -> list:
    """(image, category) for every <Category>/<file> image under directory, in name order."""
    from services.core import formats

    directory = Path(directory)
    if not directory.is_dir():
        raise SystemExit(f"--sketches: {directory} is not a directory")
    out = []
    for folder in sorted(p for p in directory.iterdir() if p.is_dir()):
        for path in sorted(folder.iterdir()):
            if path.suffix.lower() in SKETCH_SUFFIXES:
                out.append((formats.load_image(path, name=str(path)), folder.name))
    if not out:
        raise SystemExit(f"--sketches: no <Category>/*.png or *.jpg images in {directory}")
    return out


def _numbers(text: str | None, kind, default: tuple) -> tuple:
    return default if text is None else tuple(kind(x) for x in text.split(",") if x.strip())


def calibrate_index(index_dir: Path, sketches: Path, config_path: Path | None = None, candidates: str | None = None,
                    offsets: str | None = None, min_gain: int | None = None, dry_run: bool = False) -> dict:
    """Calibrate the index in index_dir from the sketches folder and (unless dry_run) save it; the
    result as JSON. candidates, offsets: comma-separated, as on the command line; None: the defaults."""
    from services.retrieval import category_calibration as cc
    from services.retrieval.index import SketchIndex
    from services.retrieval.server import load_config

    index = SketchIndex.load(index_dir)
    try:
        result = cc.calibrate_categories(
            index, read_sketches(sketches), _numbers(candidates, int, cc.TURNS_TRIED),
            cc.MIN_GAIN if min_gain is None else min_gain, load_config(config_path).pooling,
            _numbers(offsets, float, cc.OFFSETS_TRIED))
    except ValueError as exc:
        raise SystemExit(f"calibrate: {exc}") from None
    if not dry_run:
        index.set_category_calibration(result.turns, result.offsets)
        index.save(index_dir)
    return {**result.to_json(), "written": not dry_run}


def run_calibrate(args) -> int:
    print(json.dumps(calibrate_index(args.index, args.sketches, args.config, args.candidates, args.offsets,
                                     args.min_gain, args.dry_run)))
    return 0
