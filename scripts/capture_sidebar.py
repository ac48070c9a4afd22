# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""Pictures of the add-on's sidebar from a real Blender window on a virtual screen.

    python scripts/capture_sidebar.py --root DIR [--output-dir docs/images] [--scene NAME...]
        [--display :20] [--context PX] [--raw-dir DIR]

A developer tool (not part of the tests). DIR is a Debian root holding a `blender` binary
(docs: ../shared/docs/blender-notes.md, "A real Blender binary and its GUI"): this script copies
the add-on and scripts/sidebar_scenes.py into DIR/tmp/mvc_capture, starts Xvfb on the host (its
socket is reachable from the root), runs `chroot DIR blender --factory-startup` per scene, opens
the sidebar's MVC Cage tab with Ctrl+Wheel (xdotool), takes the screen with xwd and writes the
sidebar (with PX pixels of the viewport to its left) as docs/images/sidebar_NAME.png. Needs root
(chroot), and on the host xvfb, x11-apps (xwd), netpbm and xdotool.

Scenes (sidebar_scenes.py): bound, cage, handle, two_targets, error, open_cage, bind_error,
subdivision, fit, progress. The README shows sidebar_bound, sidebar_cage, sidebar_error and
sidebar_subdivision (the default --scene).
"""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _arguments  # noqa: E402
import _blend_files  # noqa: E402

README_SCENES = ["bound", "cage", "error", "subdivision"]
ALL_SCENES = ["bound", "cage", "handle", "two_targets", "error", "open_cage", "bind_error",
              "subdivision", "fit", "progress"]
TAB = "MVC Cage"
INSIDE = Path("/tmp/mvc_capture")  # the exchange folder as Blender in the root sees it


# -- calibration ----------------------------------------------------------------------------------
# The contexts of _sidebar_calibration.CALIBRATION, and the part of the panel's width holding the
# text measured (the rest holds a second button, or the property's value).
CALIBRATION_CONTEXTS = {
    "label": (0.0, 1.0), "icon": (0.0, 1.0), "box": (0.0, 1.0), "operator": (0.0, 1.0),
    "operator_half": (0.0, 0.5), "split_label": (0.0, 0.42), "checkbox": (0.0, 1.0),
    "split_checkbox": (0.0, 1.0), "box_split_label": (0.0, 0.42), "row_label_half": (0.0, 0.5),
    "subpanel_label": (0.0, 1.0), "header": (0.0, 1.0), "subpanel_header": (0.0, 1.0),
}
# Bands of text before the rows: the panel's header (and the sub-panel's).
HEADERS_BEFORE = {"header": 0, "subpanel_label": 2}


def parser() -> _arguments.Parser:
    p = _arguments.Parser(__file__, description="Capture the sidebar from a real Blender window.")
    p.add_argument("--root", type=Path, required=True,
                   help="Debian root whose `blender` runs the window (chroot)")
    p.add_argument("--output-dir", type=Path, default=_blend_files.ROOT / "docs" / "images",
                   help="folder the pictures are written to (default: docs/images)")
    p.add_argument("--scene", nargs="+", default=README_SCENES, choices=ALL_SCENES + ["all"],
                   help="scenes to capture (default: the README's three; 'all' for every one)")
    p.add_argument("--display", default=":20", help="the virtual screen (started if not running)")
    p.add_argument("--context", type=int, default=0,
                   help="pixels of the viewport kept left of the sidebar (default 0)")
    p.add_argument("--raw-dir", type=Path, default=None,
                   help="also keep the whole screens here (full-size PNGs)")
    p.add_argument("--calibrate", nargs="*", metavar="CONTEXT",
                   choices=list(CALIBRATION_CONTEXTS),
                   help="instead of the scenes: find, per layout context, the widest text the "
                        "sidebar draws whole (the budgets of tests/ui_width.py)")
    p.add_argument("--calibration-file", type=Path,
                   default=_blend_files.ROOT / "tests" / "data" / "sidebar_calibration.json",
                   help="where --calibrate writes its results (default: %(default)s)")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds per scene")
    return p


# -- images ---------------------------------------------------------------------------------------

def read_ppm(data: bytes) -> np.ndarray:
    """(H,W,3) uint8 from a binary PPM (P6, maxval 255) as xwdtopnm writes it."""
    fields, position = [], 0
    while len(fields) < 4:
        while data[position:position + 1].isspace():
            position += 1
        if data[position:position + 1] == b"#":
            position = data.index(b"\n", position) + 1
            continue
        end = position
        while not data[end:end + 1].isspace():
            end += 1
        fields.append(data[position:end])
        position = end
    if fields[0] != b"P6" or int(fields[3]) != 255:
        raise _blend_files.Failure(f"unexpected image format {fields[0]!r} maxval {fields[3]!r}")
    width, height = int(fields[1]), int(fields[2])
    pixels = np.frombuffer(data, np.uint8, width * height * 3, position + 1)
    return pixels.reshape(height, width, 3)


def screenshot(display: str) -> np.ndarray:
    xwd = subprocess.run(["xwd", "-root", "-silent", "-display", display], check=True,
                         capture_output=True).stdout
    ppm = subprocess.run(["xwdtopnm"], input=xwd, check=True, capture_output=True).stdout
    return read_ppm(ppm)


def write_png(pixels: np.ndarray, path: Path, colours: int = 256) -> None:
    """Quantised to `colours` (small files; UI pictures have few colours), then PNG."""
    height, width, _ = pixels.shape
    ppm = f"P6 {width} {height} 255\n".encode() + np.ascontiguousarray(pixels).tobytes()
    quantised = subprocess.run(["pnmquant", str(colours)], input=ppm, check=True,
                               capture_output=True).stdout
    png = subprocess.run(["pnmtopng", "-compression", "9"], input=quantised, check=True,
                         capture_output=True).stdout
    path.write_bytes(png)


def panels_bottom(changed: np.ndarray, x: int, top: int, bottom: int, gap: int = 16) -> int:
    """The row under the sidebar's last panel. changed : (H,W) bool, the pixels that changed
    with the viewport's background (below and between the panels the sidebar shows the
    viewport: region overlap). Column x is just inside the panels' left edge; panels are a few
    rows apart, so `gap` changed rows in a row end them (the viewport's grid lines, unchanged,
    show further down)."""
    column = changed[top:bottom, x]
    last, run = None, 0
    for row, was_changed in enumerate(column):
        if not was_changed:
            last, run = row, 0
        elif last is not None:
            run += 1
            if run >= gap:
                break
    return top + last + 6 if last is not None else bottom


TEXT_BRIGHTNESS = 140  # text pixels are brighter than this; backgrounds and outlines darker


def text_bands(pixels: np.ndarray, left: int, right: int, top: int, bottom: int) -> list:
    """[(first row, last row, text extent in pixels)] of every band of rows holding text."""
    bright = pixels[top:bottom, left:right].max(axis=2) > TEXT_BRIGHTNESS
    has_text = bright.any(axis=1)
    bands, start = [], None
    for row, flag in enumerate(list(has_text) + [False]):
        if flag and start is None:
            start = row
        elif not flag and start is not None:
            columns = np.flatnonzero(bright[start:row].any(axis=0))
            bands.append((top + start, top + row - 1, int(columns[-1] - columns[0] + 1)))
            start = None
    return bands


def calibrate(pixels: np.ndarray, state: dict, context: str) -> dict:
    """The widest row drawn whole and the narrowest cut one, from the drawn text's extents: a
    whole text is as wide as blf says (give or take a constant for the side bearings and the
    icon), a cut one is narrower."""
    x, y, width, height = state["sidebar"]
    panel_left, panel_right = x + 10, x + width - 30  # inside the panels, left of the tabs
    low, high = CALIBRATION_CONTEXTS[context]
    span = panel_right - panel_left
    left, right = panel_left + int(low * span), panel_left + int(high * span)
    bottom = state["bottom"]
    rows = state["rows"]
    # The panel's header comes first; the viewport below the panel is not looked at.
    skip = HEADERS_BEFORE.get(context, 1)
    if context == "header":
        # A top-level panel's header does not cut its text: the text runs under the drag grip
        # at the right. Readable is what ends 3 pixels left of the grip.
        first, last, _ = text_bands(pixels, left, right, y, bottom)[0]
        columns = np.flatnonzero((pixels[first:last + 1, left:right].max(axis=2)
                                  > TEXT_BRIGHTNESS).any(axis=0))
        gaps = np.flatnonzero(np.diff(columns) > 3)
        right = left + int(columns[gaps[-1] + 1]) - 3
    bands = text_bands(pixels, left, right, y, bottom)[skip:skip + len(rows)]
    if len(bands) != len(rows):
        raise _blend_files.Failure(f"{context}: {len(bands)} text rows found, {len(rows)} drawn")
    offsets = [extent - width for (_, _, extent), (_, width) in zip(bands, rows)]
    offset = int(np.median(offsets[:4]))  # the narrowest rows are drawn whole
    # Side bearings move a whole text's extent by a pixel or two; a cut loses at least three.
    whole = [width for (_, width), off in zip(rows, offsets) if off >= offset - 2]
    cut = [width for (_, width), off in zip(rows, offsets) if off < offset - 2]
    return {"context": context, "widest_whole": max(whole) if whole else None,
            "narrowest_cut": min(cut) if cut else None, "offset": offset,
            "extent_minus_width": offsets}


def write_calibration(args, state: dict, results: dict) -> None:
    """Keep the contexts measured before (a run may measure a few) and write the file."""
    path = args.calibration_file
    old = json.loads(path.read_text()) if path.exists() else {}
    contexts = {**old.get("contexts", {}), **results}
    path.write_text(json.dumps({
        "about": "Widest text (blf.dimensions, UI font at 11 px) that the sidebar draws whole, "
                 "per layout context, at the default sidebar width; measured by "
                 "scripts/capture_sidebar.py --calibrate",
        "blender": state["blender"], "sidebar_width": state["sidebar"][2],
        "screen": state["window"], "contexts": contexts}, indent=1) + "\n")
    print(f"wrote {path}", flush=True)


# -- Blender in the root --------------------------------------------------------------------------

def xdotool(display: str, *args: str) -> None:
    subprocess.run(["xdotool", *args], check=True, env={**os.environ, "DISPLAY": display})


def start_display(display: str):
    """Xvfb on display unless one answers there already; returns the process started, or None."""
    probe = subprocess.run(["xdpyinfo", "-display", display], capture_output=True)
    if probe.returncode == 0:
        return None
    process = subprocess.Popen(["Xvfb", display, "-screen", "0", "1600x1000x24", "+extension",
                                "GLX", "+render", "-noreset"], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    for _ in range(50):
        time.sleep(0.2)
        if subprocess.run(["xdpyinfo", "-display", display], capture_output=True).returncode == 0:
            return process
    process.terminate()
    raise _blend_files.Failure(f"Xvfb did not start on {display}")


def stage(root: Path) -> Path:
    """Copy the add-on and the scenes script (with its calibration module) into the root;
    returns the host-side folder."""
    exchange = root / INSIDE.relative_to("/")
    shutil.rmtree(exchange, ignore_errors=True)
    exchange.mkdir(parents=True)
    shutil.copytree(_blend_files.ROOT / "mvc_cage_addon", exchange / "mvc_cage_addon",
                    ignore=shutil.ignore_patterns("__pycache__"))
    for script in ("sidebar_scenes.py", "_sidebar_calibration.py"):
        shutil.copy(_blend_files.ROOT / "scripts" / script, exchange / script)
    proc = root / "proc"
    if not os.path.ismount(proc):
        subprocess.run(["mount", "-t", "proc", "proc", str(proc)], check=True)
    return exchange


def read_state(exchange: Path) -> dict:
    try:
        return json.loads((exchange / "state.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


def wait_for(exchange: Path, condition, timeout: float, what: str, process) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        state = read_state(exchange)
        if state.get("error"):
            raise _blend_files.Failure(f"the scene failed in Blender: {state['error']}")
        if condition(state):
            return state
        if process.poll() is not None:
            raise _blend_files.Failure(f"Blender exited ({process.returncode}) while waiting for "
                                       f"{what}")
        time.sleep(0.2)
    raise _blend_files.Failure(f"timed out waiting for {what}")


def fresh_state(exchange: Path, process, timeout: float) -> dict:
    """The scene's state written after this call (Blender writes it every 0.2 s)."""
    now = time.time()
    return wait_for(exchange, lambda s: s.get("time", 0) > now + 0.1, timeout,
                    "a new state", process)


def open_tab(args, exchange: Path, process, x: int, y: int) -> None:
    """Ctrl+Wheel over the sidebar's tabs (at x, y: elsewhere the viewport may take the wheel)
    until the MVC Cage tab shows, one step at a time."""
    xdotool(args.display, "mousemove", str(x), str(y))
    for _ in range(12):
        if fresh_state(exchange, process, args.timeout).get("category") == TAB:
            return
        xdotool(args.display, "keydown", "ctrl", "click", "5", "keyup", "ctrl")
        time.sleep(0.3)
    raise _blend_files.Failure(f"the sidebar never showed the {TAB} tab")


def capture(args, exchange: Path, scene: str) -> tuple[np.ndarray, dict]:
    """Run Blender on the scene and write its picture; returns the whole screen and the scene's
    last state."""
    for name in ("state.json", "quit", "recolour"):
        (exchange / name).unlink(missing_ok=True)
    log = open(exchange / f"{scene}.log", "w")
    command = ["chroot", str(args.root), "env", f"DISPLAY={args.display}",
               "LIBGL_ALWAYS_SOFTWARE=1", "HOME=/root", "blender", "--factory-startup",
               "--python", str(INSIDE / "sidebar_scenes.py"), "--", "--scene", scene,
               "--exchange", str(INSIDE), "--addon-parent", str(INSIDE)]
    process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
    try:
        state = wait_for(exchange, lambda s: s.get("built"), args.timeout, "the scene", process)
        x, y, width, height = state["sidebar"]
        xdotool(args.display, "mousemove", str(x + width // 2), str(y + height // 2))
        xdotool(args.display, "key", "Escape")  # a splash screen, if any
        open_tab(args, exchange, process, x + width - 12, y + 30)
        # Off the sidebar: nothing under the pointer is highlighted in the picture.
        xdotool(args.display, "mousemove", str(max(x - 300, 10)), str(y + height // 2))
        state = wait_for(exchange, lambda s: s.get("ready"), args.timeout, "the scene's state",
                         process)
        time.sleep(1.5)  # the last redraw
        pixels = screenshot(args.display)
        if fresh_state(exchange, process, args.timeout).get("category") != TAB:
            raise _blend_files.Failure(f"the sidebar left the {TAB} tab before the picture")
        (exchange / "recolour").write_text("")
        wait_for(exchange, lambda s: s.get("recoloured"), args.timeout, "the new background",
                 process)
        for _ in range(30):  # software OpenGL redraws slowly: until the viewport changed
            time.sleep(0.5)
            recoloured = screenshot(args.display)
            changed = (recoloured != pixels).any(axis=2)
            if changed[y:y + height, x - 40].mean() > 0.5:  # the viewport left of the sidebar
                break
        (exchange / "recolour").unlink()
        state["bottom"] = panels_bottom(changed, x + 12, y, y + height)
        if args.raw_dir:
            args.raw_dir.mkdir(parents=True, exist_ok=True)
            write_png(pixels, args.raw_dir / f"screen_{scene}.png")
            write_png(recoloured, args.raw_dir / f"screen_{scene}_recoloured.png")
        left = max(x - args.context, 0)
        bottom = state["bottom"]
        path = args.output_dir / f"sidebar_{scene}.png"
        write_png(pixels[y:bottom, left:x + width], path)
        print(f"wrote {path} ({path.stat().st_size // 1024} KiB, Blender {state['blender']})",
              flush=True)
        return pixels, state
    finally:
        (exchange / "quit").write_text("")
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        log.close()


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    if not (args.root / "usr" / "bin" / "blender").exists():
        raise _blend_files.InputError(f"{args.root} has no usr/bin/blender")
    scenes = ALL_SCENES if "all" in args.scene else args.scene
    if args.calibrate is not None:
        scenes = [f"calibrate_{context}" for context in args.calibrate or CALIBRATION_CONTEXTS]
    args.output_dir.mkdir(parents=True, exist_ok=True)
    exchange = stage(args.root)
    display = start_display(args.display)
    try:
        results = {}
        for scene in scenes:
            pixels, state = capture(args, exchange, scene)
            if args.calibrate is not None:
                context = scene[len("calibrate_"):]
                results[context] = calibrate(pixels, state, context)
                results[context]["texts"] = state["rows"]
                print(context, {k: results[context][k] for k in
                                ("widest_whole", "narrowest_cut", "offset")}, flush=True)
        if results:
            write_calibration(args, state, results)
    finally:
        if display is not None:
            display.terminate()
            display.wait()
    return 0


if __name__ == "__main__":
    _blend_files.run(main, __file__)
