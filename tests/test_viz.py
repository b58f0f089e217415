"""Meshcat playback (chompjax.viz): the exported page rendered in a real (headless) browser,
the live viewer's sockets and shutdown, and errors for folders that are not plans."""

import dataclasses
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from chompjax import viz

CHROMIUM = next((p for p in (shutil.which(n) for n in ("chromium", "chromium-browser",
                                                         "google-chrome")) if p), None)
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not installed (CI installs Debian's chromium; "
                             "locally: apt-get install chromium)")


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory):
    """A small real plan (2 steps, n = 30) written by chompjax.report.write_plan
    (``CHOMPJAX_TEST_PLAN_DIR`` names an existing plan folder to use instead)."""
    if os.environ.get("CHOMPJAX_TEST_PLAN_DIR"):
        return os.environ["CHOMPJAX_TEST_PLAN_DIR"]
    from chompjax import report
    from chompjax.scenario import load_scenario, with_planner
    from chompjax.task import Planner

    sc = with_planner(load_scenario("pr2-paper"), n=30, max_iters=20)
    sc = dataclasses.replace(sc, task=dataclasses.replace(sc.task, max_steps=2))
    out = str(tmp_path_factory.mktemp("plan"))
    report.write_plan(Planner(sc).plan(), out)
    return out


def screenshot(html: str, png: str) -> np.ndarray:
    from PIL import Image

    profile = os.path.join(os.path.dirname(png), "chromium-profile")
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
           f"--user-data-dir={profile}", f"--screenshot={png}", "--window-size=800,600",
           "--hide-scrollbars", "--virtual-time-budget=2000", "file://" + os.path.abspath(html)]
    subprocess.run(cmd, capture_output=True, timeout=120, check=False)
    assert os.path.isfile(png), "chromium wrote no screenshot"
    return np.asarray(Image.open(png).convert("RGB")).astype(int)


def colour_pixels(img: np.ndarray, rgb: int, tol: int = 12) -> int:
    want = np.array([(rgb >> 16) & 255, (rgb >> 8) & 255, rgb & 255])
    return int(np.sum(np.all(np.abs(img - want) <= tol, axis=-1)))


def teal_pixels(img: np.ndarray) -> int:
    """The (lit) cylinder: green and blue about equal, well above red."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(np.sum((np.abs(g - b) < 25) & (g > r + 60)))


@needs_chromium
def test_exported_page_shows_scene_and_moves(plan_dir, tmp_path):
    pd = viz.PlaybackData(plan_dir)
    imgs = {}
    for name, frame in (("start", 0), ("end", -1)):
        html = str(tmp_path / f"{name}.html")
        assert viz.export_html(plan_dir, html, frame=frame, play=False) == html
        size = os.path.getsize(html)
        assert 1e5 < size < 15e6, size
        img = screenshot(html, str(tmp_path / f"{name}.png"))
        assert img.std() > 10, "blank page"
        assert teal_pixels(img) > 300, "the cylinder is not visible"
        ring = viz._rgb_hex(viz.strain_rgb(pd.strain[frame]))
        assert colour_pixels(img, ring) > 20, f"no ring pixels of colour {ring:06x}"
        imgs[name] = img
    diff = np.abs(imgs["start"] - imgs["end"]).max(-1)
    assert np.mean(diff > 30) > 0.002, "the start and end of the animation look the same"
    with open(tmp_path / "start.html", encoding="utf-8") as f:
        text = f.read()
    assert "chompjax-overlay" in text and "MeshCat.Viewer" in text


def dump_dom(html: str, tmp: str, budget_ms: int = 2000) -> str:
    profile = os.path.join(tmp, "chromium-profile-dom")
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
           f"--user-data-dir={profile}", "--window-size=800,600", "--dump-dom",
           f"--virtual-time-budget={budget_ms}", "file://" + os.path.abspath(html)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    return r.stdout


def overlay_data(dom: str) -> dict:
    """The data-* attributes of the header overlay in a dumped DOM."""
    import re

    tag = re.search(r'<div id="chompjax-overlay"[^>]*>', dom)
    assert tag, "no overlay in the page"
    return dict(re.findall(r'data-(\w+)="([^"]*)"', tag.group(0)))


def project(pd, points: np.ndarray, size=(800, 600)) -> np.ndarray:
    """Pixel (column, row) of world points in the page's camera: at pivot + offset looking at
    the pivot, z up, meshcat's vertical field of view (a pinhole model written here)."""
    pivot, off = viz._camera(pd)
    eye = pivot + off
    f = -off / np.linalg.norm(off)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    v = np.atleast_2d(points) - eye
    x, y, z = v @ r, v @ u, v @ f
    W, H = size
    focal = 0.5 * H / np.tan(np.radians(0.5 * viz.CAMERA_FOV_DEG))
    return np.stack([0.5 * W + focal * x / z, 0.5 * H - focal * y / z], -1)


def read_display(pd, img: np.ndarray) -> int:
    """The number the seven-segment display shows in a screenshot: each segment is on when
    the display's colour covers the pixels round its projected centre."""
    origin, rot, unit = viz.step_display_layout(pd)
    want = np.array([(viz.DISPLAY_COLOR >> 16) & 255, (viz.DISPLAY_COLOR >> 8) & 255,
                     viz.DISPLAY_COLOR & 255])
    value = 0
    for d in range(2):
        on = ""
        for seg in "abcdefg":
            centre = viz.segment_centre(origin, rot, unit, d, seg)
            c, rr = np.round(project(pd, centre)[0]).astype(int)
            patch = img[max(rr - 1, 0):rr + 2, max(c - 1, 0):c + 2]
            if np.mean(np.all(np.abs(patch - want) <= 40, axis=-1)) > 0.5:
                on += seg
        assert on == "" or on in viz._DIGITS, f"digit {d}: segments {on!r} are no digit"
        value = 10 * value + (0 if on == "" else viz._DIGITS.index(on))
    return value


@needs_chromium
def test_page_frames_cylinder_and_ring_and_step_display_agrees(plan_dir, tmp_path):
    """The page opens on the cylinder and the ring (not the whole robot), and the step
    display in the scene shows the header's step: read from the pixels at a static frame,
    and, while playing, the scene's own segment visibility against the header."""
    pd = viz.PlaybackData(plan_dir)
    k = int(np.flatnonzero(pd.steps == pd.steps.max())[2])   # in the last step, after its start
    html = str(tmp_path / "k.html")
    viz.export_html(plan_dir, html, frame=k, play=False)
    img = screenshot(html, str(tmp_path / "k.png"))
    H, W = img.shape[:2]
    # framing: the cylinder fills a good part of the view, the ring is drawn thick
    teal = (np.abs(img[..., 1] - img[..., 2]) < 25) & (img[..., 1] > img[..., 0] + 60)
    assert teal.mean() > 0.04, f"the cylinder covers only {100 * teal.mean():.1f} % of the view"
    rows = np.flatnonzero(teal.any(1))
    assert rows[-1] - rows[0] > 0.3 * H
    ring = viz._rgb_hex(viz.strain_rgb(pd.strain[k]))
    assert colour_pixels(img, ring) > 400, "the ring is a few pixels wide"
    # the camera model of the test agrees with the page: the top centre is teal
    top = np.asarray(pd.arrays["cylinder_top_centre"], float)
    c, r = np.round(project(pd, top)[0]).astype(int)
    assert teal[r - 2:r + 3, c - 2:c + 3].mean() > 0.5
    # the step display shows the header's step
    hdr = overlay_data(dump_dom(html, str(tmp_path)))
    assert int(hdr["step"]) == int(pd.steps[k]) == read_display(pd, img)
    assert hdr["digit"] == hdr["step"]
    # playing: the header and the scene's display are updated in the same frame
    html = str(tmp_path / "play.html")
    viz.export_html(plan_dir, html, frame=0, play=True)
    hdr = overlay_data(dump_dom(html, str(tmp_path), budget_ms=3000))
    assert int(hdr["frame"]) > 0, "the animation did not play"
    assert hdr["digit"] == hdr["step"], hdr


def test_playback_data_is_real_time_and_consistent(plan_dir):
    pd = viz.PlaybackData(plan_dir, every=5)
    arr = pd.arrays
    assert pd.idx[0] == 0 and pd.idx[-1] == len(arr["t"]) - 1
    # animation frame numbers / fps = trajectory time: real-time playback
    np.testing.assert_allclose(pd.frame_times / pd.fps, arr["t"][pd.idx] - arr["t"][0])
    # the ring polylines end at the grasp points (world frame)
    cf, top = arr["cylinder_frame"], arr["cylinder_top_centre"]
    np.testing.assert_allclose(pd.ring_in[:, 0], arr["gl_in"][pd.idx] @ cf.T + top, atol=1e-6)
    # MuJoCo link poses put the gripper tool frame at the planned grasp point
    tool = pd.link_poses.get("l_gripper_palm_link")
    assert tool is not None and pd.visuals
    d = np.linalg.norm(tool[:, :3, 3] - arr["grasp_left"][pd.idx], axis=-1)
    assert np.all(d < 0.25)


def test_motion_link_poses_match_the_plan_playback(plan_dir):
    """viz.link_poses (the motion page's robot posing) and the plan playback agree: the left
    arm's links posed from its own joints alone sit where the plan's playback puts them."""
    pd = viz.PlaybackData(plan_dir, every=5)
    names = [str(n) for n in pd.arrays["joint_names"]]
    left = [names.index(j) for j in pd.robot.joint_names("left")]
    q = np.asarray(pd.arrays["q"])[pd.idx][:, left]
    poses = viz.link_poses(pd.robot, "left", q, ["l_gripper_palm_link", "no_such_link"])
    assert list(poses) == ["l_gripper_palm_link"]
    np.testing.assert_allclose(poses["l_gripper_palm_link"],
                               pd.link_poses["l_gripper_palm_link"], atol=1e-9)
    with pytest.raises(ValueError, match="not in robot"):
        viz._link_poses(pd.robot, ["no_such_joint"], q[:, :1], ["l_gripper_palm_link"])


def test_strain_colours_and_decimation():
    assert viz.strain_rgb(-0.2) == viz.strain_rgb(0.0)
    g, r = viz.strain_rgb(0.0), viz.strain_rgb(viz.STRAIN_RED)
    assert g[1] > g[0] and r[0] > r[1]
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=5)
    v, f = viz.decimate(np.asarray(m.vertices), np.asarray(m.faces), 2000)
    assert 100 < len(f) <= 2000 and f.max() < len(v)
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0, atol=0.05)


def test_not_a_plan_gives_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="plan folder not found"):
        viz.main_view(str(tmp_path / "missing"), html=str(tmp_path / "x.html"))
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(FileNotFoundError, match="is not a chompjax plan"):
        viz.export_html(str(tmp_path), str(tmp_path / "x.html"))
    (tmp_path / "trajectory.npz").write_bytes(b"not a zip")
    (tmp_path / "report.json").write_text("{}")
    with pytest.raises(ValueError, match="readable chompjax plan"):
        viz.export_html(str(tmp_path), str(tmp_path / "x.html"))
    assert not (tmp_path / "x.html").exists()
    r = subprocess.run([sys.executable, "-m", "chompjax.viz", str(tmp_path / "missing")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "plan folder not found" in r.stderr


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_live_viewer_binds_localhost_and_exits_cleanly(plan_dir):
    import urllib.request

    psutil = pytest.importorskip("psutil")
    proc = subprocess.Popen([sys.executable, "-u", "-m", "chompjax.viz", plan_dir],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url, t0, lines = None, time.time(), []
        while time.time() - t0 < 120:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            lines.append(line)
            if "http://" in line:
                url = line.split("http://", 1)[1].split()[0]
                break
        assert url, "no URL printed: " + "".join(lines)
        host, port = url.split("/")[0].split(":")
        port = int(port)
        assert host == "127.0.0.1"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/static/", timeout=10) as r:
            assert r.status == 200 and b"MeshCat" in r.read()
        listen = [c for c in psutil.Process(proc.pid).net_connections(kind="inet")
                  if c.status == psutil.CONN_LISTEN]
        assert port in [c.laddr.port for c in listen]
        assert listen and all(c.laddr.ip == "127.0.0.1" for c in listen), listen
        ports = [c.laddr.port for c in listen]
        proc.send_signal(signal.SIGINT)  # Ctrl-C
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0, out
        assert "server closed" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not psutil.pid_exists(proc.pid) or psutil.Process(proc.pid).status() == "zombie"
    assert not any(_listening(p) for p in ports), ports
