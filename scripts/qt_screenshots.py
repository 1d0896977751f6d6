"""The README's desktop-client screenshots, from a real X window driven like a person drives it.

    python scripts/qt_screenshots.py [--out docs/images] [--mesh Chair/101]

Starts a virtual X server (Xvfb, unless --display names a running one), the four services on a
database of real PSB meshes (the integration tests' 20: four classes x 5; built and cached the
first time, or --models/--index), and the window on Qt's xcb platform. A driver thread then works
the whole loop with real X input from xdotool: Ctrl+O and the file dialog to import a sparse scan
of a PSB mesh, a drag to turn it, the brush tracing the mesh's outline, Ctrl+R, a click on a hit,
Ctrl+E, F1; after each step it captures the screen with ImageMagick's `import`, and at the end
tiles the steps into qt_loop.png. Needs xvfb, xdotool and imagemagick (scripts/setup_system.sh).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import getpass
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SCREEN = (1600, 1000)
CLASSES = ("Chair", "Cup", "FourLeg", "Vase")
PER_CLASS = 5
INDEX_BUILD = {"descriptor": "galif-bof", "view_set": "opensse-102", "vocab_size": 256}
STEPS = ("sketch", "hits", "overlay", "contours")  # the loop's tiles, in order
CALL_S = 600.0


def psb_database(cache: Path, psb: Path) -> tuple[Path, Path]:
    """The first PER_CLASS meshes of each class and their index (built once, kept in cache)."""
    from services.retrieval.build import build_index

    models = cache / "integration-models"
    for cls in CLASSES:
        (models / cls).mkdir(parents=True, exist_ok=True)
        for path in sorted((psb / cls).glob("*.off"), key=lambda p: int(p.stem))[:PER_CLASS]:
            if not (models / cls / path.name).is_file():
                shutil.copy(path, models / cls / path.name)
    index = cache / "-".join(["integration-index", *map(str, INDEX_BUILD.values())])
    if not (index / "manifest.json").is_file():
        print(f"building the index of {models} (once) ...", flush=True)
        build_index(models, index, progress=False, **INDEX_BUILD)
    return models, index


def xvfb(display: str) -> subprocess.Popen:
    proc = subprocess.Popen(
        ["Xvfb", display, "-screen", "0", f"{SCREEN[0]}x{SCREEN[1]}x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 30
    while subprocess.run(["xdpyinfo", "-display", display], capture_output=True).returncode != 0:
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"Xvfb did not start on {display}")
        time.sleep(0.2)
    return proc


class Driver:
    """Real input (xdotool) and real captures (import) from a thread; reads of the window's state
    run in the UI thread through on_main()."""

    def __init__(self, window, out: Path):
        from PySide6.QtCore import QObject, Signal

        class Bridge(QObject):
            call = Signal(object)

        self.window, self.out = window, out
        self.bridge = Bridge()
        self.bridge.call.connect(lambda job: job())  # queued: runs in the UI thread

    def on_main(self, fn):
        future: concurrent.futures.Future = concurrent.futures.Future()

        def job():
            try:
                future.set_result(fn())
            except BaseException as exc:  # noqa: BLE001 - handed to the driver thread
                future.set_exception(exc)

        self.bridge.call.emit(job)
        return future.result(timeout=CALL_S)

    @staticmethod
    def xdo(*args) -> None:
        subprocess.run(["xdotool", *map(str, args)], check=True)

    def focus(self, widget=None) -> None:
        """X's input focus to the widget's window: no window manager gives it, and Qt takes a
        window's shortcuts only while it is the active one."""
        wid = self.on_main(lambda: int((widget or self.window).window().winId()))
        self.xdo("windowfocus", "--sync", wid)
        time.sleep(0.3)

    def key(self, keys: str) -> None:
        self.xdo("key", "--clearmodifiers", keys)
        time.sleep(0.3)

    def drag(self, points, button: int = 1) -> None:
        """One press-move-release through the points (screen pixels), as one xdotool run."""
        (x0, y0), rest = points[0], points[1:]
        args = ["mousemove", round(x0), round(y0), "mousedown", button]
        for x, y in rest:
            args += ["mousemove", round(x), round(y)]
        self.xdo(*args, "mouseup", button)

    def click(self, x: float, y: float) -> None:
        self.xdo("mousemove", round(x), round(y), "click", 1)

    def wait(self, what: str, predicate, timeout: float = CALL_S) -> None:
        deadline = time.monotonic() + timeout
        while not self.on_main(predicate):
            if time.monotonic() > deadline:
                raise RuntimeError(f"timed out waiting for {what}")
            time.sleep(0.2)

    def idle(self) -> None:
        time.sleep(0.3)
        self.wait("the call to end", lambda: not self.window.runner.busy)
        if self.on_main(self.window.banner.isVisible):
            raise RuntimeError(self.on_main(self.window.banner.label.text))
        time.sleep(0.5)  # the last repaint

    def shot(self, name: str) -> Path:
        path = self.out / f"qt_{name}.png"
        subprocess.run(["import", "-window", "root", str(path)], check=True)
        print("wrote", path, flush=True)
        return path

    def canvas_origin(self) -> tuple[float, float]:
        def where():
            p = self.window.canvas.mapToGlobal(self.window.canvas.rect().topLeft())
            return p.x(), p.y()

        return self.on_main(where)


def _centre(widget) -> tuple[int, int]:
    p = widget.mapToGlobal(widget.rect().center())
    return p.x(), p.y()


def the_loop(d: Driver, stack, scan_path: Path, scan, model_id: str) -> None:
    from PySide6.QtWidgets import QApplication

    from services.core.geometry import Normalization
    from simulation.tracing import traced_strokes
    from simulation.user import user_camera

    w = d.window
    d.wait("the window", lambda: w.isVisible() and w.canvas.width() > 100, 60)
    time.sleep(1.0)
    cx, cy = d.canvas_origin()

    # No window manager: keys go to the window under the pointer, so it rests on the canvas.
    width, height = d.on_main(lambda: (w.canvas.width(), w.canvas.height()))
    x, y = cx + width / 2, cy + height / 2
    d.xdo("mousemove", round(x), round(y))
    d.focus()
    # Import through File > Import (Ctrl+O) and Qt's own file dialog.
    d.key("ctrl+o")
    d.wait("the file dialog", lambda: QApplication.activeModalWidget() is not None, 30)
    time.sleep(1.0)
    dialog = d.on_main(QApplication.activeModalWidget)
    d.xdo("mousemove", *d.on_main(lambda: _centre(dialog)))
    d.focus(dialog)
    d.xdo("type", "--delay", "20", str(scan_path))
    d.key("Return")
    d.idle()
    d.xdo("mousemove", round(x), round(y))
    d.focus()
    # Turn it with a drag to a 3/4 view from above.
    d.drag([(x - i * 4, y + i * 2) for i in range(26)])  # 40 degrees round, 20 up
    time.sleep(0.5)
    # Trace the mesh's outline with the brush, as a person would.
    _, pose = user_camera(scan, Normalization.of(scan.points))
    camera = d.on_main(w.canvas.camera)
    d.key("b")
    token = stack.token_for("screenshots")
    for stroke in traced_strokes(stack.addresses["render"], model_id, pose, camera, token=token):
        d.drag([(cx + u, cy + v) for u, v in stroke])
    time.sleep(0.5)
    d.shot("sketch")

    d.key("ctrl+r")
    d.wait("the busy bar's stage", lambda: "step" in w.stage_label.text(), 60)  # the server's own stage
    d.shot("busy")
    d.idle()
    d.shot("hits")

    # Choose the scanned mesh among the hits (else the best), with a click on its thumbnail.
    def hit_centre():
        ids = [h.hit.model_id for h in w.workflow.hits[w.workflow.current]]
        row = ids.index(model_id) if model_id in ids else 0
        strip = w.hit_strip
        p = strip.viewport().mapToGlobal(strip.visualItemRect(strip.item(row)).center())
        return p.x(), p.y()

    d.click(*d.on_main(hit_centre))
    d.idle()
    d.xdo("mousemove", round(x), round(y))  # back over the canvas, for the keys
    d.focus()
    d.shot("overlay")

    d.key("ctrl+e")
    d.idle()
    d.key("ctrl+3")  # the contours over the cloud alone read best
    d.shot("contours")
    d.key("ctrl+3")

    d.key("F1")
    d.wait("the shortcut sheet", lambda: w._sheet is not None and w._sheet.isVisible(), 30)
    time.sleep(0.5)
    d.shot("shortcuts")
    d.on_main(w._sheet.close)


def tile(out: Path) -> Path:
    """The loop's steps side by side, two by two, in one picture."""
    target = out / "qt_loop.png"
    tiles = [str(out / f"qt_{s}.png") for s in STEPS]
    subprocess.run(
        ["montage", *tiles, "-tile", "2x2", "-geometry", "800x500+4+4", "-background", "#dddddd", str(target)],
        check=True,
    )
    print("wrote", target, flush=True)
    return target


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    p.add_argument("--mesh", default="Chair/101", help="the PSB mesh to scan (CLASS/ID, one of the database's)")
    p.add_argument("--models", type=Path, default=None)
    p.add_argument("--index", type=Path, default=None)
    p.add_argument("--display", default=None, help="a running X display (default: start Xvfb on :77)")
    args = p.parse_args(argv)

    psb = Path(os.environ.get("CLOUDSKETCH_SHARED_DATA", ROOT.parent / "shared" / "data")) / "psb_watertight"
    cache = Path(os.environ.get("CLOUDSKETCH_TEST_CACHE", Path.home() / ".cache" / "cloudsketch"))
    models, index = (args.models, args.index) if args.models else psb_database(cache, psb)
    server = None if args.display else xvfb(":77")
    os.environ["DISPLAY"] = args.display or ":77"
    os.environ["QT_QPA_PLATFORM"] = "xcb"
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        return run(models, index, args.out, args.mesh)
    finally:
        if server is not None:
            server.terminate()
            server.wait(10)


def run(models: Path, index: Path, out: Path, model_id: str) -> int:
    from PySide6.QtWidgets import QApplication

    from clients.cli.up import running_stack
    from clients.qt_client.app import MainWindow
    from clients.qt_client.settings import Settings
    from services.core import formats
    from services.core.model_store import ModelStore
    from simulation.scans import make_scan

    work = Path(tempfile.mkdtemp(prefix="qt-shots-"))
    mesh, _ = ModelStore(models).load(model_id)
    # A sparse, noisy scan with a missing cap, in the mesh's own frame (no random turn): what the
    # window's auto up axis makes of a real mesh's orientation is part of the picture.
    scan = make_scan(mesh, n_points=3000, noise=0.01, cap_fraction=0.2, max_rotation_deg=0.0, seed=3)
    scan_path = work / f"scan_{model_id.replace('/', '_')}.ply"
    scan_path.write_bytes(formats.export_point_cloud(scan.points, "ply"))

    app = QApplication.instance() or QApplication(sys.argv[:1])
    with running_stack(models, index) as stack:
        settings = Settings.at(work / "cloudsketch-qt.ini")
        settings.last_folder = work
        token = stack.token_for(getpass.getuser())
        window = MainWindow(stack.addresses["session"], token, settings, remember_server=False, tls=stack.tls)
        window.confirm = lambda *a: True
        window.setGeometry(0, 0, *SCREEN)
        window.show()
        driver = Driver(window, out)
        failure: list[BaseException] = []

        def drive():
            try:
                the_loop(driver, stack, scan_path, scan, model_id)
            except BaseException as exc:  # noqa: BLE001 - reported after the window closes
                failure.append(exc)
            finally:
                driver.on_main(window.close)

        threading.Thread(target=drive, daemon=True).start()
        app.exec()
    if failure:
        raise failure[0]
    tile(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
