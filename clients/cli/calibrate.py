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


def run_calibrate(args) -> int:
    from services.retrieval.category_calibration import calibrate_categories
    from services.retrieval.index import SketchIndex
    from services.retrieval.server import load_config

    index = SketchIndex.load(args.index)
    config = load_config(args.config)
    try:
        candidates = tuple(int(d) for d in args.candidates.split(",") if d.strip())
        offsets = tuple(float(o) for o in args.offsets.split(",") if o.strip())
        result = calibrate_categories(index, read_sketches(args.sketches), candidates, args.min_gain, config.pooling,
                                      offsets)
    except ValueError as exc:
        raise SystemExit(f"calibrate: {exc}") from None
    if not args.dry_run:
        index.set_category_calibration(result.turns, result.offsets)
        index.save(args.index)
    print(json.dumps({**result.to_json(), "written": not args.dry_run}))
    return 0
