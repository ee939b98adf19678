"""The `view` executable in a real browser (headless Chromium, WebGL in software, driven by
playwright): live, the page draws the particles of a running sim_node where the liquid is, its
pitch slider tilts the liquid toward the low side and its buttons pause, resume and reset the node;
on a bag recorded by that node the time slider moves the frame (to the liquid run the other way);
a missing bag or a port in use exit 2 with one line naming it.

One sim_node (the coarse test tank, recording) and one viewer serve the module; the bag test plays
the recording of the live test. Pixels count as liquid when they are coloured: the background and
the grey container are not. Without Debian's chromium (`make test` installs it) the browser tests
are skipped.
"""
import contextlib
import io
import math
import re
import shutil
import signal
import socket
import subprocess
import sys

import numpy as np
import pytest

from geometry_msgs.msg import Vector3, Vector3Stamped
from std_msgs.msg import Header
from std_srvs.srv import SetBool

from conftest import FAST_SCENE, VENV_PREFIX, NodeProcess, SimProbe, ros_environment, wait_for
from sph_ros.io.bag import load_particles
from sph_ros.io.pointcloud import unpack_particles

DOMAIN = 80
G = 9.81
PITCH_DEG = 20.0
VIEWPORT = {"width": 960, "height": 540}
BROWSER_ARGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader"]
PAGE_WAIT_S = 60.0   # a software-rendered page on a loaded 2-core machine
CHROMIUM = shutil.which("chromium")
needs_chromium = pytest.mark.skipif(CHROMIUM is None,
                                    reason="chromium is not installed (Debian package chromium)")


def executable(name):
    """The venv's console script (what `make run` starts), or the module when none is installed."""
    script = VENV_PREFIX / "bin" / name
    return [str(script)] if script.is_file() else [sys.executable, "-m", f"sph_ros.nodes.{name}"]


def start_view(log_dir, *args, name="view"):
    process = NodeProcess(executable("view") + ["--port", "0", *args],
                          ros_environment(DOMAIN), log_dir, name)
    try:
        found = wait_for(lambda: re.search(r"^view: (http://127\.0\.0\.1:\d+)$",
                                           process.output(), re.M)
                         or (not process.alive() and "exited"), timeout=60,
                         what="the viewer's address")
        assert found != "exited", f"the viewer exited: {process.output()}"
    except BaseException:
        process.kill()
        raise
    return process, found.group(1)


def stop(process):
    """SIGINT: the process exits 0, and said nothing went wrong on its way."""
    process.signal(signal.SIGINT)
    try:
        assert process.wait(15) == 0, process.output()
        assert "Traceback" not in process.output() and "cannot draw" not in process.output(), \
            process.output()
    finally:
        process.kill()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
        yield browser
        browser.close()


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """(sim_node, viewer, its address, probe, bag path): the node records from its start."""
    folder = tmp_path_factory.mktemp("view")
    bag = folder / "run"
    ros_args = [*FAST_SCENE, "-p", "publish_rate:=10", "-p", f"record:={bag}",
                "-p", "record_rate:=5"]
    with contextlib.ExitStack() as cleanup:   # each process is ended, whatever ending another did
        node = NodeProcess(executable("sim_node") + ["--ros-args", *ros_args],
                           ros_environment(DOMAIN, NUMBA_NUM_THREADS=1), folder, "sim_node")
        cleanup.callback(stop, node)
        probe = SimProbe(DOMAIN, name="view_probe")
        cleanup.callback(probe.close)
        try:
            probe.wait_cloud(timeout=120, what="the first cloud")
        except AssertionError:
            raise AssertionError("no cloud from sim_node; its output:\n" + node.output())
        viewer, url = start_view(folder)
        cleanup.callback(stop, viewer)
        yield node, viewer, url, probe, bag


def open_page(browser, url, ready):
    """A page of `url` once its panel shows the text `ready` (a regex)."""
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(url, timeout=PAGE_WAIT_S * 1000, wait_until="domcontentloaded")
    wait_for(lambda: re.search(ready, panel_text(page)), timeout=PAGE_WAIT_S, interval=0.25,
             what=f"{ready!r} on the page")
    # viser's notice that WebGL runs in software would cover a corner of the scene.
    close = page.locator(".mantine-Notification-closeButton")
    if close.count():
        close.first.click(force=True)
    return page


def drawn(page, least=300):
    """The liquid mask once the page shows at least `least` liquid pixels."""
    def enough():
        mask = liquid(page)[0]
        return (mask,) if mask.sum() >= least else None
    return wait_for(enough, timeout=PAGE_WAIT_S, interval=0.25,
                    what=f"{least} liquid pixels on the page")[0]


def liquid(page):
    """(liquid mask (rows, columns) bool, screenshot RGB) of the scene left of the panel: the
    coloured pixels (the colour map is saturated; background, container and shadows are grey)."""
    from PIL import Image
    rgb = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(np.int16)
    panel = page.get_by_text("colour by").first.bounding_box()
    saturated = rgb.max(axis=2) - rgb.min(axis=2) > 40
    mask = np.zeros_like(saturated)
    # Clear of the panel, and of the axes gizmo in the lower left corner.
    mask[:-80, 80:int(panel["x"]) - 20] = saturated[:-80, 80:int(panel["x"]) - 20]
    return mask, rgb


def panel_text(page):
    return page.locator("body").inner_text()


def number_input(page, label):
    """The number box beside the slider labelled `label`."""
    slider_id = page.locator("label", has_text=label).first.get_attribute("for")
    return page.locator(f'[id="{slider_id}"] + div input')


def set_number(page, label, value):
    box = number_input(page, label)
    box.fill(str(value))
    box.press("Enter")


def click(page, button):
    # Forced: the actionability checks wait for animation frames, which software WebGL makes slow.
    page.get_by_role("button", name=button).click(force=True)


@needs_chromium
def test_live_page_draws_tilts_and_pauses(live, browser):
    node, viewer, url, probe, _ = live
    gravity = probe.subscribe(Vector3Stamped, "gravity")   # matched while the page loads
    page = open_page(browser, url, r"simulated time: \d+\.\d{3} s")
    try:
        # The first frame: liquid drawn, and the node's time and status in the panel.
        text = panel_text(page)
        assert "real-time factor:" in text and "sim_node: " in text, text
        assert "m/s" in text, text   # the legend of the default field, speed
        _, columns = np.nonzero(drawn(page))
        middle = int(np.median(columns))
        rest_right, rest_left = int((columns > middle).sum()), int((columns < middle).sum())

        # The pitch slider publishes tilt's gravity; the liquid runs to +x, the right of the view.
        wait_for(lambda: probe.node.count_publishers("/gravity") > 0, timeout=30,
                 what="the viewer's gravity publisher")
        set_number(page, "pitch (deg)", PITCH_DEG)
        msg = gravity.wait_count(1, timeout=30, what="gravity from the page")[-1]
        pitch = math.radians(PITCH_DEG)
        assert msg.header.frame_id == "container"
        np.testing.assert_allclose([msg.vector.x, msg.vector.y, msg.vector.z],
                                   [G * math.sin(pitch), 0.0, -G * math.cos(pitch)], atol=1e-9)
        probe.wait_cloud(lambda t, cloud: unpack_particles(cloud)["x"].mean() > 0.03, timeout=60,
                         what="the liquid's centre 3 cm toward +x")

        def tilted():
            _, cols = np.nonzero(liquid(page)[0])
            right, left = int((cols > middle).sum()), int((cols < middle).sum())
            return (right, left) if right > 1.5 * left * max(rest_right / rest_left, 1.0) else None
        wait_for(tilted, timeout=PAGE_WAIT_S, interval=0.25,
                 what=f"more liquid right of column {middle} than left "
                 f"(at rest {rest_right} right, {rest_left} left)")

        # Pause and Resume reach the node (its /diagnostics say so); Reset starts time over.
        click(page, "Pause")
        probe.wait_diagnostics(lambda v: v["paused"] == "true", timeout=30, what="the node paused")
        wait_for(lambda: "paused: true" in panel_text(page), timeout=30, what="'paused: true'")
        click(page, "Resume")
        probe.wait_diagnostics(lambda v: v["paused"] == "false", timeout=30,
                               what="the node running again")
        before, _ = probe.wait_cloud(what="a cloud before the reset")
        click(page, "Reset")
        probe.wait_cloud(lambda t, c: t < before, timeout=30, what="the simulated time reset")
    finally:
        page.close()


def surface_pixels(page):
    """The count of scene pixels (left of the panel, whose buttons are blue too) in the surface's
    blue, which no field's colour map (viridis) draws: blue well above red and green."""
    rgb = liquid(page)[1]
    panel = page.get_by_text("colour by").first.bounding_box()
    scene = rgb[:-80, 80:int(panel["x"]) - 20]
    r, g, b = scene[..., 0], scene[..., 1], scene[..., 2]
    return int(((b > 120) & (b - r > 100) & (b - g > 40)).sum())


@needs_chromium
def test_live_page_draws_the_published_surface(live, browser):
    """A surface Marker on `surface` (what sim_node's publish_surface sends) is drawn on the page:
    a sheet across the tank above the liquid shows in the surface's blue, which was not there
    before it came."""
    from visualization_msgs.msg import Marker
    from geometry_msgs.msg import Point
    _, _, url, probe, _ = live
    page = open_page(browser, url, r"simulated time: \d+\.\d{3} s")
    try:
        drawn(page)
        before = surface_pixels(page)
        publisher = probe.publisher(Marker, "surface")
        corners = [(-0.18, -0.09, 0.2), (0.18, -0.09, 0.2), (0.18, 0.09, 0.2), (-0.18, 0.09, 0.2)]
        marker = Marker(header=Header(frame_id="container"), type=Marker.TRIANGLE_LIST,
                        action=Marker.ADD)
        marker.pose.orientation.w = 1.0
        marker.points = [Point(x=x, y=y, z=z) for i in (0, 1, 2, 0, 2, 3)
                         for x, y, z in [corners[i]]]

        def shown():   # published again at each look: the first may precede the viewer's match
            publisher.publish(marker)
            return surface_pixels(page) > before + 2000
        wait_for(shown, timeout=PAGE_WAIT_S,
                 interval=0.25, what=f"the surface drawn (before it: {before} blue pixels)")
    finally:
        page.close()


@pytest.fixture(scope="module")
def recorded_bag(live):
    """The live node's recording, the liquid run to -x by a pitch of -20 degrees from here at its
    end, closed through the node's ~/record service."""
    node, _, _, probe, bag = live
    pitch = math.radians(-PITCH_DEG)
    gravity = probe.publisher(Vector3Stamped, "gravity")
    gravity.publish(Vector3Stamped(header=Header(frame_id="container"), vector=Vector3(
        x=G * math.sin(pitch), y=0.0, z=-G * math.cos(pitch))))
    tilted, _ = probe.wait_cloud(lambda t, cloud: unpack_particles(cloud)["x"].mean() < -0.03,
                                 timeout=60, what="the liquid's centre 3 cm toward -x")
    probe.wait_cloud(lambda t, cloud: t > tilted + 1e9, timeout=60, what="a second later")
    response = probe.call(SetBool, "/sim_node/record", SetBool.Request(data=False))
    assert response.success and f"bag {bag} closed" in response.message, \
        f"{response.message}\n{node.output()}"
    assert (bag / "metadata.yaml").is_file(), f"{sorted(bag.parent.iterdir())}\n{node.output()}"
    return bag


@needs_chromium
def test_bag_page_time_slider_moves_the_frame(recorded_bag, browser, tmp_path):
    frames = load_particles(recorded_bag)
    assert len(frames) > 5
    with contextlib.ExitStack() as cleanup:
        viewer, url = start_view(tmp_path, str(recorded_bag), name="view_bag")
        cleanup.callback(stop, viewer)
        page = open_page(browser, url, f"frame 1 of {len(frames)}")
        cleanup.callback(page.close)
        text = panel_text(page)
        assert re.search(rf"{len(frames)} frames over \d+\.\d{{3}} s", text), text
        _, columns = np.nonzero(drawn(page))
        middle = int(np.median(columns))
        first_right, first_left = int((columns > middle).sum()), int((columns < middle).sum())

        # The colours span the bag's range (0.5th to 99.5th percentile), the same in every frame.
        speed = np.sqrt(frames.field("vx") ** 2 + frames.field("vy") ** 2 + frames.field("vz") ** 2)
        high = float(np.percentile(speed[np.isfinite(speed)], 99.5))
        assert float(page.locator(".legend-max").inner_text()) == pytest.approx(high, rel=1e-3)

        # The slider at a frame's time shows that frame: the one with the liquid furthest toward
        # -x, the left of the view.
        k = int(np.argmin(np.nanmean(frames.field("x"), axis=1)))
        assert np.nanmean(frames.field("x")[k]) < -0.03
        set_number(page, "time (s)", f"{(frames.log_time_ns[k] - frames.log_time_ns[0]) / 1e9:.3f}")
        wait_for(lambda: f"frame {k + 1} of {len(frames)}" in panel_text(page),
                 timeout=PAGE_WAIT_S, what=f"frame {k + 1} shown")
        assert f"simulated time {frames.sim_time[k]:.3f} s" in panel_text(page)

        def tilted():
            _, cols = np.nonzero(liquid(page)[0])
            right, left = int((cols > middle).sum()), int((cols < middle).sum())
            return left > 1.5 * right * max(first_left / first_right, 1.0)
        wait_for(tilted, timeout=PAGE_WAIT_S, interval=0.25,
                 what=f"more liquid left of column {middle} than right "
                 f"(first frame {first_left} left, {first_right} right)")


def test_bad_input_exits_2_with_one_line(tmp_path):
    missing = tmp_path / "no_such_bag"
    result = subprocess.run(executable("view") + [str(missing)], capture_output=True, text=True,
                            timeout=60, env=ros_environment(DOMAIN))
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and str(missing) in lines[0], result.stderr
    assert "Traceback" not in result.stderr

    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    try:
        result = subprocess.run(executable("view") + ["--port", str(port)], capture_output=True,
                                text=True, timeout=60, env=ros_environment(DOMAIN))
    finally:
        taken.close()
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and f"127.0.0.1:{port}" in lines[0] and "in use" in lines[0], \
        result.stderr


@needs_chromium
def test_bag_screenshot_saves_the_page_at_the_chosen_time(recorded_bag, tmp_path):
    """`view BAG --screenshot PNG --at S` saves the page at that time of the bag and exits 0: the
    liquid's pixels at the frame run furthest toward -x lie left of those at the first frame."""
    from PIL import Image
    frames = load_particles(recorded_bag)
    k = int(np.argmin(np.nanmean(frames.field("x"), axis=1)))
    centres = []
    for name, at in (("first", 0.0), ("tilted", (frames.log_time_ns[k] - frames.log_time_ns[0]) / 1e9)):
        path = tmp_path / f"{name}.png"
        result = subprocess.run(executable("view") + [str(recorded_bag), "--port", "0",
                                                      "--screenshot", str(path), "--at", f"{at:.3f}"],
                                capture_output=True, text=True, timeout=180,
                                env=ros_environment(DOMAIN))
        assert result.returncode == 0, result.stdout + result.stderr
        rgb = np.asarray(Image.open(path).convert("RGB")).astype(np.int16)
        scene = rgb[:-80, 80:700]   # left of the panel, clear of the axes gizmo
        _, columns = np.nonzero(scene.max(axis=2) - scene.min(axis=2) > 40)
        assert len(columns) > 300, f"{name}: {len(columns)} liquid pixels"
        centres.append(float(columns.mean()))
    assert centres[1] < centres[0] - 10, centres
