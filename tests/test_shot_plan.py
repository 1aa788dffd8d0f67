"""The shot's plan (``addon/core/shot_plan.py``): which path each kind of shot takes, and why.

Pure: the facts are given as Starbow's Blender glue gathers them (``addon/blender/shot.py``,
tested in ``tests/test_shot.py``).  The choice is checked, never a timing.
"""

import dataclasses

import numpy as np
import pytest

from starbow.addon.core import shot_plan as sp
from starbow.addon.core.camera import CameraModel

#: A camera at rest over four frames while β is keyed 0 → 0.9 (its frames' own face sizes).
KEYED = (1024, 512, 512, 256)


def facts(n=4, **kw):
    base = dict(engine=sp.CYCLES, frames=tuple(range(1, n + 1)), width=256, height=144,
                samples=16, auto_faces=tuple((KEYED * (n // 4 + 1))[:n]))
    base.update(kw)
    return sp.ShotFacts(**base)


def test_a_single_cycles_frame_renders_direct():
    p = sp.plan_shot(facts(1))
    assert (p.method, p.capture, p.face_size, p.shared_map) == ("direct", None, None, False)
    assert "one frame" in p.reason and not p.warnings
    assert p.describe().startswith("plan: direct method (")


def test_a_camera_at_rest_shares_one_map_when_that_is_cheaper():
    few = sp.plan_shot(facts(4))  # 4 frames: four direct renders cost less than one big map
    assert few.method == "direct" and not few.shared_map
    assert "1024-px map" in few.reason
    many = sp.plan_shot(facts(400, auto_faces=(512,) * 400))
    assert many.method == "cubemap" and many.capture == "full" and many.shared_map
    assert many.face_size == 512 and "stays put" in many.reason
    assert many.estimates["one map"] < many.estimates["direct"]


def test_the_shared_map_has_the_density_the_whole_range_needs():
    faces = (256, 2048, 1024, 128) * 100
    p = sp.plan_shot(facts(400, auto_faces=faces, method="cubemap"))
    assert p.shared_map and p.face_size == 2048 == sp.range_face_size(faces)


@pytest.mark.parametrize("why, change", [
    ("the camera moves", dict(camera_still=False)),
    ("objects move", dict(movers=True)),
    ("the scene is animated", dict(static=False)),
])
def test_nothing_shares_a_map_where_frames_differ(why, change):
    for n in (4, 400):
        p = sp.plan_shot(facts(n, **change))
        assert p.method == "direct" and not p.shared_map, (why, n)
        assert why in p.reason
    # Eevee keeps a map, one per frame at each frame's own face size
    e = sp.plan_shot(facts(4, engine=sp.EEVEE, samples=4, **change))
    assert (e.method, e.capture, e.face_size, e.shared_map) == ("cubemap", "full", None, False)
    assert why in e.reason
    # --capture full says in its reason why one face size could not serve the range
    f = sp.plan_shot(facts(4, capture="full", **change))
    assert f.capture == "full" and not f.shared_map and f.face_size is None
    assert why in f.reason and "own face size" in f.reason


def test_eevee_keeps_a_map_and_shares_it_over_a_still_camera():
    p = sp.plan_shot(facts(4, engine=sp.EEVEE, samples=4))
    assert (p.method, p.capture, p.face_size, p.shared_map) == ("cubemap", "full", 1024, True)
    one = sp.plan_shot(facts(1, engine=sp.EEVEE, samples=4))
    assert (one.method, one.capture, one.face_size, one.shared_map) == (
        "cubemap", "full", None, False)
    with pytest.raises(ValueError, match="needs Cycles"):
        sp.plan_shot(facts(1, engine=sp.EEVEE, method="direct"))
    # asked for, the adaptive capture runs with Eevee too (its faces alternative is the glue's)
    assert sp.plan_shot(facts(1, engine=sp.EEVEE, capture="adaptive")).capture == "adaptive"


def test_capture_full_chooses_one_face_size_for_the_range():
    p = sp.plan_shot(facts(4, capture="full"))
    assert p.shared_map and p.face_size == max(KEYED)
    assert "one face size" in p.reason


def test_a_face_size_asked_for_is_kept():
    p = sp.plan_shot(facts(4, face_size=256))
    assert (p.method, p.capture, p.face_size, p.shared_map) == ("cubemap", "full", 256, True)
    assert "--face-size 256" in p.reason
    moving = sp.plan_shot(facts(4, face_size=256, camera_still=False))
    assert moving.face_size == 256 and not moving.shared_map and "camera moves" in moving.reason


def test_asked_for_methods_and_captures_are_followed():
    d = sp.plan_shot(facts(400, auto_faces=(64,) * 400, method="direct"))
    assert d.method == "direct" and "as asked" in d.reason
    a = sp.plan_shot(facts(400, auto_faces=(64,) * 400, capture="adaptive"))
    assert a.capture == "adaptive" and not a.shared_map  # an adaptive map is made for its β
    c = sp.plan_shot(facts(4, method="cubemap"))  # a few frames: adaptive beats a big map
    assert (c.method, c.capture, c.shared_map) == ("cubemap", "adaptive", False)
    cm = sp.plan_shot(facts(400, auto_faces=(256,) * 400, method="cubemap"))
    assert (cm.capture, cm.face_size, cm.shared_map) == ("full", 256, True)
    cmove = sp.plan_shot(facts(4, method="cubemap", camera_still=False))
    assert cmove.capture == "adaptive" and "camera moves" in cmove.reason


def test_a_map_purpose_keeps_a_full_map():
    for kw in (dict(), dict(method="direct"), dict(capture="adaptive"),
               dict(engine=sp.EEVEE)):
        p = sp.plan_shot(facts(1, purpose="map", **kw))
        assert (p.method, p.capture) == ("cubemap", "full"), kw


def test_a_costly_full_capture_is_named_with_its_cost():
    p = sp.plan_shot(facts(1, capture="full", auto_faces=(2048,)))
    assert len(p.warnings) == 1
    line = p.warnings[0]
    assert "2048-px" in line and "25.2 Mpx" in line and "256×144" in line
    assert "--method direct" in line
    ratio = float(line.split("≈ ")[1].split("×")[0])
    assert ratio > 100
    eevee = sp.plan_shot(facts(1, engine=sp.EEVEE, capture="full", auto_faces=(2048,)))
    assert "smaller --face-size" in eevee.warnings[0]
    # faces matched to a wide view, or a map shared by many frames: no warning
    assert not sp.plan_shot(facts(1, capture="full", auto_faces=(64,))).warnings
    # small faces for a small view: six render calls cost more than one, but the face size
    # is not the cause (its pixels are 3.4× the view's), so no warning
    tiny = facts(1, capture="full", face_size=32, width=64, height=32, samples=1)
    assert not sp.plan_shot(tiny).warnings
    assert sp.plan_shot(facts(1, capture="full", face_size=64, width=64, height=32,
                              samples=1)).warnings  # 12.7× the view's pixels
    assert not sp.plan_shot(facts(400, capture="full", auto_faces=(512,) * 400)).warnings
    # the automatic choice never takes a path it would warn about
    for kw in (dict(), dict(camera_still=False), dict(movers=True)):
        for n in (1, 4, 400):
            assert not sp.plan_shot(facts(n, **kw)).warnings, (kw, n)


def test_bad_facts_are_refused():
    with pytest.raises(ValueError, match="at least one frame"):
        sp.plan_shot(facts(4, frames=()))
    with pytest.raises(ValueError, match="one automatic face size per frame"):
        sp.plan_shot(facts(4, auto_faces=(64,)))


def test_the_choice_follows_the_cost_model():
    """The crossover between direct frames and one shared map is where the model puts it."""
    cheap_direct = dataclasses.replace(sp.COSTS, direct_frame=0.0)
    dear_direct = dataclasses.replace(sp.COSTS, direct_frame=100.0)
    assert sp.plan_shot(facts(16), costs=cheap_direct).method == "direct"
    assert sp.plan_shot(facts(16), costs=dear_direct).shared_map
    n = 1
    while not sp.plan_shot(facts(n)).shared_map:
        n += 1
    p = sp.plan_shot(facts(n))
    assert p.estimates["one map"] < p.estimates["direct"]
    q = sp.plan_shot(facts(n - 1))
    assert q.estimates["one map"] >= q.estimates["direct"]


def test_auto_face_size_follows_the_doppler_factor():
    rot = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])  # looks along +Y
    cam = CameraModel(320, 180, lens=18.0, sensor_width=36.0, rotation=rot)  # 90° wide
    assert sp.auto_face_size(cam, (0, 0, 0)) == 512
    assert sp.auto_face_size(cam, (0, 0.9, 0)) == 128  # D = 0.229 at the centre
    assert sp.auto_face_size(cam, (0, -0.9, 0)) == 512  # D > 1: capped
    eq = CameraModel(1024, 512, projection="EQUIRECT", rotation=rot)
    assert sp.auto_face_size(eq, (0, 0.9, 0)) == 256


ALONG_Y = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])  # a camera looking along +Y
FACE = {f.name: k for k, f in enumerate(sp.sphere.CUBE_FACES)}


def test_face_needs_follow_the_doppler_factor_where_each_face_is_read():
    """Each face's need is the rest density times min(1, D) at the finest pixel the view sends
    there (D = γ(1 − β·d)), checked against a dense reckoning of every pixel."""
    cam = CameraModel(256, 144, lens=50.0, rotation=ALONG_Y)
    n_rest = 256 * 90 / np.degrees(2 * np.arctan(18 / 50))
    rest = sp.face_needs(cam, (0, 0, 0))
    assert rest[FACE["py"]] == int(np.ceil(n_rest)) == 582
    assert sum(rest) == 582  # the view lies inside the +Y face
    for beta in ((0, 0.9, 0), (0.6, 0.3, 0.2), (0, -0.9, 0), (0.0, 0.0, 0.99)):
        got = sp.face_needs(cam, beta)
        d_obs = cam.world_directions().reshape(-1, 3)
        d_rest, dop = sp.optics.observer_to_rest(d_obs, beta)
        axis = np.argmax(np.abs(d_rest), axis=-1)
        for name, k in FACE.items():
            f = sp.sphere.CUBE_FACES[k]
            j = int(np.flatnonzero(f.forward)[0])
            sel = (axis == j) & (np.sign(d_rest[:, j]) == f.forward[j])
            if not sel.any():
                assert got[k] == 0 or got[k] <= n_rest, (beta, name)
                continue
            want = n_rest * min(1.0, dop[sel].max())
            # the subsample may miss the finest pixel by a sample's spacing, never more
            assert 0.97 * want <= got[k] <= max(1.03 * want, want + 2), (beta, name, got[k], want)
    # forward at β = 0.9: five faces, the back one unread; each coarser than at rest
    fwd = sp.face_needs(cam, (0, 0.9, 0))
    assert fwd[FACE["ny"]] == 0 and all(0 < fwd[k] < 582 for k in range(6) if k != FACE["ny"])
    # looking backward (D > 1) the need is capped at the rest density, as auto_face_size's
    assert sp.face_needs(cam, (0, -0.9, 0))[FACE["py"]] <= 583


def test_a_face_that_only_pokes_into_the_view_still_gets_its_density():
    """A cube corner just inside the view's top edge, between two sampled pixel columns: the
    +Z face reaches into the view as a triangle a few pixels wide, which no sampled pixel
    reads.  It must still be rendered at the view's density, not as an unseen face."""
    w, h, lens = 960, 540, 35.0
    half_v = np.degrees(np.arctan(18 * h / w / lens))
    el = np.radians(np.degrees(np.arcsin(1 / np.sqrt(3))) - half_v + 0.1)
    az = np.radians(45)  # the view's centre column is under the corner (1, 1, 1)
    f = np.array([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)])
    u = np.array([-np.sin(el) * np.sin(az), -np.sin(el) * np.cos(az), np.cos(el)])
    cam = CameraModel(w, h, lens=lens, rotation=np.stack([np.cross(f, u), u, -f], axis=1))
    d = cam.world_directions()
    reads_pz = (d[..., 2] >= np.abs(d[..., 0])) & (d[..., 2] >= np.abs(d[..., 1]))
    cols = np.flatnonzero(reads_pz.any(axis=0))
    assert 0 < reads_pz.sum() < 10 and len(cols) < w / sp.NEED_SAMPLES  # between two samples
    got = sp.face_needs(cam, (0, 0, 0))
    assert got[FACE["pz"]] == got[FACE["px"]] == got[FACE["py"]] > 0


def test_range_face_sizes_take_each_faces_largest_need():
    needs = [(0, 0, 582, 0, 0, 0), (224, 224, 171, 0, 183, 183), (10, 0, 0, 0, 3000, 0)]
    got = sp.range_face_sizes(needs)
    assert got == (224, 224, 584, sp.UNSEEN_FACE, sp.AUTO_FACE_MAX, 184)
    assert all(g % sp.FACE_STEP == 0 for g in got)
    assert sp.range_face_sizes([(1, 0, 0, 0, 0, 0)])[0] == sp.AUTO_FACE_MIN


def test_a_shared_map_has_each_face_at_the_density_the_frames_need():
    """Eevee, a camera at rest, β keyed 0 → 0.9: one map whose +Y face has frame 1's density
    and whose other faces have only what frame 4 needs: fewer pixels than six faces at the
    range's one face size, and the plan says so."""
    cam = CameraModel(256, 144, lens=50.0, rotation=ALONG_Y)
    betas = [(0, b, 0) for b in (0.0, 0.3, 0.6, 0.9)]
    needs = tuple(sp.face_needs(cam, b) for b in betas)
    auto = tuple(sp.auto_face_size(cam, b) for b in betas)
    p = sp.plan_shot(facts(4, engine=sp.EEVEE, samples=4, auto_faces=auto, face_needs=needs))
    assert p.shared_map and p.face_sizes == sp.range_face_sizes(needs)
    assert p.face_size == max(p.face_sizes) == 584 and p.face_sizes[FACE["py"]] == 584
    assert p.face_sizes[FACE["ny"]] == sp.UNSEEN_FACE
    assert "as the frames need them" in p.describe()
    uniform = sp.plan_shot(facts(4, engine=sp.EEVEE, samples=4, auto_faces=auto))
    assert uniform.face_sizes is None and uniform.face_size == 1024
    assert sum((f + 2) ** 2 for f in p.face_sizes) < 0.1 * 6 * (1024 + 2) ** 2
    assert p.estimates["one map"] < uniform.estimates["one map"]
    # an asked face size, a map that is the point, or frames that share no map: one size
    for kw in (dict(face_size=256), dict(purpose="map"), dict(camera_still=False)):
        q = sp.plan_shot(facts(4, engine=sp.EEVEE, samples=4, auto_faces=auto,
                               face_needs=needs, **kw))
        assert q.face_sizes is None, kw
    with pytest.raises(ValueError, match="face needs per frame"):
        sp.plan_shot(facts(4, engine=sp.EEVEE, auto_faces=auto, face_needs=needs[:2]))
