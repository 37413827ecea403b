"""The Meshcat replay: the overlay's geometry, and the saved HTML in headless Chromium.

The browser tests open the HTML that ``drake-prosthesis simulate --scenario
passive --html`` writes, in Debian's Chromium driven over the DevTools
protocol (``tools.screenshots``), and check that it loads
without script errors, that the walker, ground, contact marker and F_f arrow
are on screen, and that the overlay animates with the bodies. They skip only
when no Chromium is installed, and never under CI (``CI=true``: there they fail).
"""

from __future__ import annotations

import io

import numpy as np
import pytest
from pydrake.geometry import Meshcat

from conftest import in_ci
from drake_prosthesis.cli import main
from drake_prosthesis.plant.hybrid_plant import PNS, PS
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.sim.diagram import build_diagram
from drake_prosthesis.sim.replay_overlay import ArrowStyle
from drake_prosthesis.sim.scenarios import InitialPose, load_scenario
from drake_prosthesis.sim.simulation import initial_state
from tools.screenshots import (
    HeadlessChromium,
    find_chromium,
    load_replay,
    show_replay_at,
)

needs_chromium = pytest.mark.skipif(
    find_chromium() is None and not in_ci(),
    reason="no Chromium: install Debian's `chromium` (apt-get install chromium) to test replays")

#: Left leg ahead, right (prosthesis) leg behind: the two feet are far apart.
STRIDE = InitialPose(domain="ps", left_hip_deg=22.0, left_knee_deg=4.0, right_hip_deg=-18.0)


@pytest.fixture(scope="module")
def meshcat() -> Meshcat:
    return Meshcat()


def _overlay_at(meshcat: Meshcat, domain: int):
    """The passive diagram with its overlay, in the stride pose, stance in ``domain``."""
    built = build_diagram(load_scenario("passive"), meshcat)
    overlay = built.diagram.GetSubsystemByName("replay_overlay")
    root = built.diagram.CreateDefaultContext()
    q, v, _ = initial_state(built.plant, STRIDE)
    built.plant.set_initial_state(built.plant.GetMyMutableContextFromRoot(root), q, v, domain)
    return built, overlay, root


@pytest.mark.parametrize("domain, foot", [(PS, "prosthesis_sole"), (PNS, "left_sole")])
def test_contact_marker_is_at_the_stance_foot_of_the_domain(meshcat, domain, foot):
    built, overlay, root = _overlay_at(meshcat, domain)
    pose = overlay.pose(overlay.GetMyContextFromRoot(root))
    model = built.plant.model
    q, _ = built.plant.qv(built.plant.GetMyContextFromRoot(root))
    assert np.allclose(pose.contact[[0, 2]], model.point_position(q, foot), atol=1e-9)
    other = "left_sole" if foot == "prosthesis_sole" else "prosthesis_sole"
    # The two feet are apart, so a domain switch moves the marker.
    assert abs(pose.contact[0] - model.point_position(q, other)[0]) > 0.3


def test_force_arrow_is_F_f_rotated_out_of_the_socket_frame_at_1mm_per_N(meshcat):
    built, overlay, root = _overlay_at(meshcat, PS)
    plant = built.plant
    F_x, F_z, _ = plant.GetOutputPort("F_f").Eval(plant.GetMyContextFromRoot(root))
    pose = overlay.pose(overlay.GetMyContextFromRoot(root))
    # Independently: the socket's pitch θ about +y takes socket (F_x, F_z) to the world.
    model = PlanarModel(plant.model.urdf)
    q, _ = plant.qv(plant.GetMyContextFromRoot(root))
    th = model.frame_pitch(q, "prosthesis_thigh")
    expected = [np.cos(th) * F_x + np.sin(th) * F_z, -np.sin(th) * F_x + np.cos(th) * F_z]
    assert abs(th) > 0.2, "the stride pose tilts the socket, so the rotation matters"
    assert np.allclose(pose.force_world[[0, 2]], expected, atol=1e-9)
    assert pose.force_world[1] == 0.0
    assert np.allclose(pose.force_origin[[0, 2]], model.point_position(q, "prosthesis_thigh"))
    # Standing on the prosthesis, the human pushes it down with about body weight.
    assert pose.force_world[2] < -300.0
    assert pose.arrow_length_m == pytest.approx(np.hypot(F_x, F_z) / 1000.0)


def test_forced_publish_draws_the_overlay_in_meshcat():
    meshcat = Meshcat()
    built, overlay, root = _overlay_at(meshcat, PS)
    assert not meshcat.HasPath(overlay.force_path)
    built.diagram.ForcedPublish(root)
    for path in (f"{overlay.contact_path}/marker", f"{overlay.force_path}/shaft/cylinder",
                 f"{overlay.force_path}/tip/head/cone"):
        assert meshcat.HasPath(path), path


# --- the saved HTML in a browser ----------------------------------------------------
@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay")
    html, log = out / "replay.html", out / "run.npz"
    assert main(["simulate", "--scenario", "passive", "--no-progress", "--html", str(html),
                 "--log", str(log)]) == 0
    return html, dict(np.load(log))


@pytest.fixture(scope="module")
def page(replay):
    with HeadlessChromium(960, 720) as browser:
        load_replay(browser, replay[0])
        yield browser


def _image(png: bytes) -> np.ndarray:
    from PIL import Image
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def _show(page, path: list[str], visible: bool) -> None:
    page.evaluate(f"viewer.scene_tree.find({path!r}).object.visible = {str(visible).lower()};"
                  " viewer.set_dirty();")
    page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))",
                  await_promise=True)


def _scene(page, *paths: str) -> dict:
    """Position, quaternion, scale and visibility of scene-tree objects, by path."""
    js = ", ".join(f"{p!r}: f({p.strip('/').split('/')!r})" for p in paths)
    return page.evaluate(f"""(() => {{
        const f = p => {{ const o = viewer.scene_tree.find(p).object;
            return {{position: o.position.toArray(), quaternion: o.quaternion.toArray(),
                     scale: o.scale.toArray(), visible: o.visible}}; }};
        return {{{js}}}; }})()""")


def _rotate_z(quaternion) -> np.ndarray:
    """The +z axis rotated by a three.js (x, y, z, w) quaternion."""
    x, y, z, w = quaternion
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


@needs_chromium
def test_replay_loads_and_shows_walker_ground_contact_and_force(page, tmp_path):
    show_replay_at(page, 0.03)
    png = page.screenshot()
    (tmp_path / "replay.png").write_bytes(png)
    full = _image(png)
    _show(page, ["drake", "visualizer", "human_prosthesis"], False)
    _show(page, ["overlay"], False)
    ground_only = _image(page.screenshot())
    _show(page, ["drake"], False)
    background = _image(page.screenshot())
    for path in (["drake"], ["drake", "visualizer", "human_prosthesis"], ["overlay"]):
        _show(page, path, True)
    assert page.errors == [], f"script errors in the replay: {page.errors}"

    h, w, _ = full.shape
    walker = np.abs(full - ground_only).max(axis=2) > 30
    assert walker.sum() > 0.003 * h * w, f"no walker on screen (see {tmp_path / 'replay.png'})"
    rows, cols = np.nonzero(walker)
    # Standing, seen from the side: tall, narrow, in the middle of the view.
    assert rows.max() - rows.min() > 0.35 * h
    assert cols.max() - cols.min() < 0.25 * w
    assert 0.3 * w < np.median(cols) < 0.7 * w
    ground = np.abs(ground_only - background).max(axis=2) > 10
    assert ground[rows.max():].mean() > 0.3, "the ground should fill the view below the feet"
    r, g, b = (full[..., i] for i in range(3))
    magenta = (r > 120) & (b > 100) & (g < 0.5 * np.minimum(r, b))
    green = (g > 100) & (g > 1.5 * r) & (g > 1.5 * b)
    assert magenta.sum() > 100 and magenta[~walker].sum() == 0, "the F_f arrow is missing"
    marker_rows = np.nonzero(green & walker)[0]
    assert len(marker_rows) > 30, "the contact marker is missing"
    assert marker_rows.min() > rows.min() + 0.8 * (rows.max() - rows.min()), (
        "the contact marker should be at the feet")


@needs_chromium
def test_replay_animates_the_overlay_with_the_bodies(page, replay):
    _, log = replay
    paths = ("/overlay/F_f", "/overlay/F_f/shaft", "/overlay/F_f/tip/head", "/overlay/contact",
             "/drake/visualizer/human_prosthesis/torso")
    head = ArrowStyle().head_length_m
    model = PlanarModel(build_diagram(load_scenario("passive")).plant.model.urdf)
    nq = model.nq
    seen = {}
    for k in (0, len(log["t"]) // 4):
        t = float(log["t"][k])
        show_replay_at(page, t)
        s = _scene(page, *paths)
        length = s["/overlay/F_f/shaft"]["scale"][2] + head * s["/overlay/F_f/tip/head"]["scale"][0]
        F_x, F_z, _ = log["F_f"][k]
        th = model.frame_pitch(log["x"][k, :nq], "prosthesis_thigh")
        f = np.array([np.cos(th) * F_x + np.sin(th) * F_z, -np.sin(th) * F_x + np.cos(th) * F_z])
        assert s["/overlay/F_f"]["visible"]
        assert length == pytest.approx(np.hypot(*f) / 1000.0, rel=2e-2, abs=2e-3), t
        direction = _rotate_z(s["/overlay/F_f"]["quaternion"])
        assert np.allclose(direction[[0, 2]], f / np.hypot(*f), atol=0.02), t
        assert np.allclose(s["/overlay/contact"]["position"], [0.0, 0.0, 0.0], atol=1e-6)
        seen[t] = (length, s["/drake/visualizer/human_prosthesis/torso"]["position"][2])
    (t0, (len0, z0)), (t1, (len1, z1)) = sorted(seen.items())
    assert len0 > 0.5 and len1 < 0.5 * len0, "F_f falls off as the walker collapses"
    assert z1 < z0 - 0.005, "the bodies animate in the same recording"
    show_replay_at(page, None)
    end = _scene(page, "/drake/visualizer/human_prosthesis/torso")
    assert end["/drake/visualizer/human_prosthesis/torso"]["position"][2] < 0.7 * z0
    assert page.errors == []


# --- a walk: the view follows the walker ---------------------------------------------
@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    out = tmp_path_factory.mktemp("walk")
    html, log = out / "walk.html", out / "walk.npz"
    assert main(["simulate", "--scenario", "paper-sim", "--controller", "id-clf-qp-ff",
                 "--steps", "2", "--no-progress", "--html", str(html), "--log", str(log)]) == 0
    return html, dict(np.load(log))


@needs_chromium
def test_walking_replay_keeps_the_walker_in_view(walk, tmp_path):
    html, log = walk
    model = PlanarModel(build_diagram(load_scenario("paper-sim")).plant.model.urdf)
    nq = model.nq

    def hip_x(k: int) -> float:
        return float(model.point_position(log["x"][k, :nq], "prosthesis_thigh")[0])

    early, late = 3, len(log["t"]) - 4
    assert hip_x(late) - hip_x(early) > 1.0, "two steps carry the hip over a metre"
    with HeadlessChromium(800, 600) as browser:
        load_replay(browser, html)
        for k in (early, late):
            t = float(log["t"][k])
            show_replay_at(browser, t)
            png = browser.screenshot()
            (tmp_path / f"walk_{t:.2f}.png").write_bytes(png)
            full = _image(png)
            _show(browser, ["drake", "visualizer", "human_prosthesis"], False)
            _show(browser, ["overlay"], False)
            scene_only = _image(browser.screenshot())
            _show(browser, ["drake", "visualizer", "human_prosthesis"], True)
            _show(browser, ["overlay"], True)
            h, w, _ = full.shape
            walker = np.abs(full - scene_only).max(axis=2) > 30
            rows, cols = np.nonzero(walker)
            assert walker.sum() > 0.003 * h * w, f"no walker at t = {t} ({tmp_path})"
            assert 0.35 * w < np.median(cols) < 0.65 * w, f"walker off-centre at t = {t}"
            assert 0.25 * h < np.median(rows) < 0.75 * h, f"walker off-centre at t = {t}"
            # The scene, not the camera, carries the shift: its roots sit at −x_hip.
            s = _scene(browser, "/drake", "/overlay")
            for root in ("/drake", "/overlay"):
                assert s[root]["position"][0] == pytest.approx(-hip_x(k), abs=0.03), (root, t)
        assert browser.errors == []
