"""The studio's scene switches (make_take's lighting, clothes, skin, distractors), each measured
on a tiny render (2 cameras, 240x180, 4 frames, 1 sample) against the default take of the
same seed: the same room, rig and motion, only the switch differs.

Actor pixels come from the exact silhouette (the actor rendered alone), garment pixels from
the ground-truth bones projected into it (the middle of a thigh is trouser, of the trunk shirt).
"""
import argparse
import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
cv2 = pytest.importorskip("cv2")

from markerless_mocap.core.calib_io import load_calibration  # noqa: E402
from markerless_mocap.core.errors import MocapInputError  # noqa: E402
from markerless_mocap.core.joints import TRC_JOINTS  # noqa: E402
from markerless_mocap.core.trc import read_trc  # noqa: E402
from markerless_mocap.core.video import FrameSource  # noqa: E402
from markerless_mocap.studio import take as T  # noqa: E402
from markerless_mocap.studio.render import render_actor_mask  # noqa: E402
from markerless_mocap.studio.room import ROOM_HALF, sun_direction  # noqa: E402

TINY = dict(motion="arms", seed=0, n_cameras=2, resolution=(240, 180), frames=4, fps=30, samples=1)
J = {n: i for i, n in enumerate(TRC_JOINTS)}


def _frames(path):
    with FrameSource(path) as src:
        return np.stack([src.read(i) for i in range(src.frame_count)])


def _grey(im):
    return cv2.cvtColor(im, cv2.COLOR_BGR2GRAY).astype(np.float32)


def _load(d, scene=None):
    """The take in ``d``: summary, cameras, videos / plates (camera -> (F, H, W, 3) uint8 BGR),
    joints (F, 15, 3) and, with its kept ``scene``, the actor's exact masks (camera -> (F, H, W))."""
    with open(os.path.join(d, "take.json")) as f:
        s = json.load(f)
    cams = load_calibration(os.path.join(d, "calib.toml"))
    t = {"dir": d, "summary": s, "cams": cams,
         "video": {c.name: _frames(os.path.join(d, "videos", c.name + ".mp4")) for c in cams},
         "plate": {c.name: _frames(os.path.join(d, "plates", c.name + ".mp4")) for c in cams},
         "joints": read_trc(os.path.join(d, "gt", "joints.trc"))["positions"]}
    if scene is not None:
        objs = {o.data.get("mocap_name"): o for o in scene.objects if o.type == "CAMERA"}
        actor = [o for o in scene.collection.children_recursive if o.name.startswith("Studio Actor")][0]
        actor = list(actor.all_objects)
        for ob in actor:
            ob.hide_render = False                 # make_take hid them for the plates
        t["mask"] = {c.name: np.stack([render_actor_mask(scene, objs[c.name], f, actor)
                                       for f in range(s["frames"])]) for c in cams}
    return t


def _make(d, **kw):
    """make_take with TINY (overridden by ``kw``), the actor's masks taken from the kept scene."""
    before = set(bpy.data.scenes)
    T.make_take(d, keep_scene=True, **dict(TINY, **kw))
    scene = (set(bpy.data.scenes) - before).pop()
    try:
        return _load(d, scene)
    finally:
        T._remove_scene(scene)


_CACHE = {}


def take_of(tmp_path_factory, name, **kw):
    """The take of condition ``name`` (make_take keywords ``kw``), rendered once per module."""
    if name not in _CACHE:
        _CACHE[name] = _make(str(tmp_path_factory.mktemp(name)), **kw)
    return _CACHE[name]


@pytest.fixture(scope="module")
def default(tmp_path_factory):
    return take_of(tmp_path_factory, "default")


def _segment_pixels(t, segments, fracs=(0.3, 0.7), erode=True, kind="video"):
    """BGR pixels (N, 3) of the actor on the middle ``fracs`` of the GT bones ``segments``
    ((joint, joint) pairs), every camera and frame, inside its exact mask (eroded 1 px);
    ``kind`` "plate": the plate's (first frame) at the same pixels."""
    out = []
    for c in t["cams"]:
        for f in range(t["summary"]["frames"]):
            m = t["mask"][c.name][f].astype(np.uint8)
            if erode:
                m = cv2.erode(m, np.ones((3, 3), np.uint8))
            im = t["video"][c.name][f] if kind == "video" else t["plate"][c.name][0]
            for a, b in segments:
                A, B = t["joints"][f, J[a]], t["joints"][f, J[b]]
                s = np.linspace(fracs[0], fracs[1], 25)[:, None]
                uv = np.round(c.project(A + s * (B - A))).astype(int)
                W, H = c.size
                ok = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
                uv = np.unique(uv[ok], axis=0)
                uv = uv[m[uv[:, 1], uv[:, 0]] > 0]
                out.append(im[uv[:, 1], uv[:, 0]].astype(np.float32))
    return np.concatenate(out)


TRUNK = [("sacroiliac", "vc7")]
LEGS = [("l_hip", "l_knee"), ("r_hip", "r_knee"), ("l_knee", "l_ankle"), ("r_knee", "r_ankle")]
SHINS = [("l_knee", "l_ankle"), ("r_knee", "r_ankle")]
ARMS = [("l_shoulder", "l_elbow"), ("r_shoulder", "r_elbow"), ("l_elbow", "l_wrist"), ("r_elbow", "r_wrist")]


def _floor_pixels(t, radii=(0.45, 0.9)):
    """Plate BGR pixels (N, 3) of the floor on rings of ``radii`` m around the actor's feet (frame 0)."""
    feet = 0.5 * (t["joints"][0, J["l_ankle"]] + t["joints"][0, J["r_ankle"]])
    a = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    P = np.array([[feet[0] + r * np.cos(x), feet[1] + r * np.sin(x), 0.0] for r in radii for x in a])
    return _world_pixels(t, P, "plate")


def _wall_pixels(t):
    """Plate BGR pixels of the walls, 0.8-2.4 m up, on a grid over the three walls."""
    h = ROOM_HALF
    u = np.linspace(-h + 0.3, h - 0.3, 40)
    P = [[x, h, z] for x in u for z in (0.8, 1.6, 2.4)] + [[s * h, y, z] for s in (-1, 1) for y in u
                                                         for z in (0.8, 1.6, 2.4)]
    return _world_pixels(t, np.array(P), "plate")


def _world_pixels(t, P, kind):
    out = []
    for c in t["cams"]:
        P1 = P[c.in_front(P)]
        uv = np.round(c.project(P1)).astype(int)
        W, H = c.size
        ok = (uv[:, 0] >= 2) & (uv[:, 0] < W - 2) & (uv[:, 1] >= 2) & (uv[:, 1] < H - 2)
        uv = uv[ok]
        out.append(t[kind][c.name][0][uv[:, 1], uv[:, 0]].astype(np.float32))
    return np.concatenate(out)


# ----------------------------------------------------------------------------------------- lighting

def _mean_level(t, kind="video"):
    return {c.name: float(np.mean([_grey(im).mean() for im in t[kind][c.name]])) for c in t["cams"]}


def _tiny_cli(out, extra):
    from markerless_mocap.headless import studio as H
    p = argparse.ArgumentParser()
    H.add_arguments(p)
    argv = ["--motion", "arms", "--cameras", "2", "--resolution", "240x180", "--frames", "4",
            "--seed", "0", "--samples", "1", "--out", out]
    assert H.run(p.parse_args(argv + extra)) == 0


def test_dim_lighting_mean_level(default, tmp_path):
    """lighting="dim" (through the CLI): every camera's mean grey level 58-82, take and plate,
    where the studio lighting of the same room gives well over 120."""
    _tiny_cli(str(tmp_path), ["--lighting", "dim"])
    dim = _load(str(tmp_path))
    s = dim["summary"]
    assert s["conditions"]["lighting"] == "dim" and s["room"]["lighting"]["name"] == "dim"
    assert s["room"]["sun_elevation_deg"] is None           # no sun: the lamp is the only light
    lv, lp, ls = _mean_level(dim), _mean_level(dim, "plate"), _mean_level(default)
    print("dim mean level", lv, "plate", lp, "studio", ls)
    for c in lv:
        assert 58 < lv[c] < 82 and 58 < lp[c] < 82, (c, lv[c], lp[c])
        assert ls[c] > 120
    # the same gt as the default take: lighting changes nothing of the actor
    with open(os.path.join(dim["dir"], "gt", "joints.trc")) as f1, \
            open(os.path.join(default["dir"], "gt", "joints.trc")) as f2:
        assert f1.read() == f2.read()


def _shadow_ratios(t, d):
    """(take grey / plate grey) on the floor where the shadows of the trunk, legs and head fall
    along the light direction ``d``, outside the actor's silhouette (dilated), every camera and
    frame, and each shadow point's distance (m) from the feet: two arrays (N,)."""
    ratios, dist = [], []
    for f in range(t["summary"]["frames"]):
        Jf = t["joints"][f]
        body = [Jf[J["sacroiliac"]] + s * (Jf[J["vc7"]] - Jf[J["sacroiliac"]]) for s in np.linspace(0.2, 1.0, 9)]
        body += [Jf[J[a]] + s * (Jf[J[b]] - Jf[J[a]]) for a, b in LEGS for s in (0.3, 0.5, 0.7)]
        body += [Jf[J["skullbase"]] + [0, 0, 0.06]]
        body = np.array(body)
        S = body - (body[:, 2] / d[2])[:, None] * d          # along d down to z = 0
        feet = 0.5 * (Jf[J["l_ankle"]] + Jf[J["r_ankle"]])
        far = np.linalg.norm((S - feet)[:, :2], axis=1)
        for c in t["cams"]:
            m = cv2.dilate(t["mask"][c.name][f].astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
            uv = np.round(c.project(S)).astype(int)
            W, H = c.size
            ok = c.in_front(S) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
            ok[ok] &= ~m[uv[ok, 1], uv[ok, 0]]
            a = _grey(t["video"][c.name][f])[uv[ok, 1], uv[ok, 0]]
            b = _grey(t["plate"][c.name][0])[uv[ok, 1], uv[ok, 0]]
            ratios += list(a / np.maximum(b, 1.0))
            dist += list(far[ok])
    return np.array(ratios), np.array(dist)


def test_hard_lighting_long_sharp_shadow(default, tmp_path_factory):
    """lighting="hard": where the shadows of the trunk, legs and head are predicted from the
    recorded sun direction, the floor is darker than in the plate by about half, out to the
    head's, over 2.2 m from the feet; the studio's own (softer, higher) sun darkens its
    predicted shadow far less."""
    hard = take_of(tmp_path_factory, "hard", lighting="hard")
    r = hard["summary"]["room"]
    assert 20 <= r["sun_elevation_deg"] <= 35 and r["lighting"]["sun_angle_deg"] < 1
    ratio, dist = _shadow_ratios(hard, sun_direction(r["sun_elevation_deg"], r["sun_azimuth_deg"]))
    r0 = default["summary"]["room"]
    ratio0, dist0 = _shadow_ratios(default, sun_direction(r0["sun_elevation_deg"], r0["sun_azimuth_deg"]))
    far = dist > 1.8
    print(f"hard: take/plate grey in the shadow {np.median(ratio):.3f} on {len(ratio)} px, "
          f"{np.median(ratio[far]):.3f} on the {far.sum()} px over 1.8 m from the feet, shadow "
          f"{dist.min():.2f}-{dist.max():.2f} m long; studio: {np.median(ratio0):.3f} on {len(ratio0)} px, "
          f"{dist0.min():.2f}-{dist0.max():.2f} m")
    assert len(ratio) > 40 and np.median(ratio) < 0.6
    assert dist.max() > 2.2 and far.sum() > 5 and np.median(ratio[far]) < 0.75
    assert np.median(ratio0) > np.median(ratio) + 0.15


# ------------------------------------------------------------------------------------------ clothes

@pytest.mark.parametrize("clothes,lo,hi", [("black", 0, 40), ("dark_grey", 40, 95), ("white", 150, 256)])
def test_plain_clothes_levels(default, tmp_path_factory, clothes, lo, hi):
    """clothes black / dark_grey / white: the median grey of the shirt and trousers pixels."""
    t = take_of(tmp_path_factory, clothes, clothes=clothes)
    px = _segment_pixels(t, TRUNK + LEGS)
    g = np.median(px.mean(1))
    g0 = np.median(_segment_pixels(default, TRUNK + LEGS).mean(1))
    print(f"{clothes}: median grey of the clothes {g:.1f} on {len(px)} px (default clothes {g0:.1f})")
    assert len(px) > 100 and lo <= g < hi
    assert t["summary"]["actor"]["look"]["clothes"] == clothes and t["summary"]["conditions"]["clothes"] == clothes


def _dist(a, b):
    return float(np.linalg.norm(np.median(a, 0) - np.median(b, 0)))


def _chroma(px):
    m = np.median(px, 0)
    return m / m.sum()


def _against_plate(t, segments, fracs):
    """Median RGB distance between the actor's pixels on ``segments`` and the plate's at the
    same pixels: what a background model compares."""
    a = _segment_pixels(t, segments, fracs)
    b = _segment_pixels(t, segments, fracs, kind="plate")
    return float(np.median(np.linalg.norm(a - b, axis=1)))


def test_floor_clothes(default, tmp_path_factory):
    """clothes "floor": trousers of the floor's own material.  Being upright they are lit less
    than the floor (and the floor's gloss reflects the sky), so they look a darker shade of it:
    the shins differ from the floor behind them (the plate at their pixels) far less than the
    default, black or white trousers do."""
    fl = take_of(tmp_path_factory, "floor", clothes="floor")
    assert fl["summary"]["actor"]["look"]["trousers"].startswith("floor material")
    d = {name: _against_plate(t, SHINS, (0.2, 0.8)) for name, t in
         (("floor", fl), ("default", default), ("black", take_of(tmp_path_factory, "black", clothes="black")),
          ("white", take_of(tmp_path_factory, "white", clothes="white")))}
    shins, floor = _segment_pixels(fl, SHINS, (0.2, 0.8)), _floor_pixels(fl)
    print("shins against the plate behind them (RGB distance):", {k: round(v, 1) for k, v in d.items()},
          f"; floor-dressed shins {np.median(shins, 0)} (BGR), the floor around the feet {np.median(floor, 0)}")
    assert d["floor"] < 60
    assert all(d["floor"] < 0.7 * d[k] for k in ("default", "black", "white"))


def test_wall_clothes(default, tmp_path_factory):
    """clothes "wall": a top of the walls' material: its hue is the walls' (chromaticity within
    0.02, the default shirt's is not) and it differs from the plate behind it less than the
    default shirt does."""
    wa = take_of(tmp_path_factory, "wall", clothes="wall")
    assert wa["summary"]["actor"]["look"]["shirt"] == "wall material"
    walls = _wall_pixels(wa)
    trunk, trunk0 = _segment_pixels(wa, TRUNK), _segment_pixels(default, TRUNK)
    c, c0, cw = _chroma(trunk), _chroma(trunk0), _chroma(walls)
    d, d0 = _against_plate(wa, TRUNK, (0.3, 0.7)), _against_plate(default, TRUNK, (0.3, 0.7))
    print(f"wall-dressed trunk {np.median(trunk, 0)} (BGR), walls {np.median(walls, 0)}: chromaticity distance "
          f"{np.linalg.norm(c - cw):.3f} (default shirt {np.linalg.norm(c0 - cw):.3f}); against the plate "
          f"behind it {d:.1f} (default {d0:.1f})")
    assert np.linalg.norm(c - cw) < 0.02 and np.linalg.norm(c0 - cw) > 0.04
    assert d < 0.85 * d0


def test_bare_limbs_and_skin_types(default, tmp_path_factory):
    """clothes "bare": the upper arms and shins are skin: they follow the skin type (skin 1,
    very light, against skin 6, very dark: far brighter) while the tank top does not; the
    default actor's upper arms are sleeved."""
    light = take_of(tmp_path_factory, "bare_skin1", clothes="bare", skin=1)
    dark = take_of(tmp_path_factory, "bare_skin6", clothes="bare", skin=6)
    for t, k in ((light, 1.0), (dark, 6.0)):
        assert t["summary"]["conditions"]["skin"] == k and t["summary"]["actor"]["look"]["clothes"] == "bare"
    grey = {}
    for name, t in (("skin1", light), ("skin6", dark), ("default", default)):
        parts = (("upper arms", ARMS[:2], (0.35, 0.85)), ("shins", SHINS, (0.2, 0.7)), ("top", TRUNK, (0.4, 0.8)))
        grey[name] = {part: _segment_pixels(t, segs, fr) for part, segs, fr in parts}
        print(name, {k: np.median(v, 0).tolist() for k, v in grey[name].items()})
    for part, lo, hi in (("upper arms", 1.8, 9), ("shins", 1.8, 9), ("top", 0.85, 1.15)):
        r = np.median(grey["skin1"][part].mean(1)) / np.median(grey["skin6"][part].mean(1))
        print(f"{part}: grey skin 1 / skin 6 = {r:.2f}")
        assert lo < r < hi, (part, r)
    for name in ("skin1", "skin6"):
        assert _dist(grey[name]["upper arms"], grey["default"]["upper arms"]) > 30


# -------------------------------------------------------------------------------------- distractors

def _torso_pixels(c, rec, t_s):
    """Pixels (N, 2) int of walker ``rec``'s torso axis at time ``t_s`` (s) in camera ``c``."""
    from markerless_mocap.studio.distractors import pose_at
    pos, _, drop, _ = pose_at(rec, [t_s])
    h = rec["height"]
    P = np.array([[pos[0, 0], pos[0, 1], z * h - drop[0]] for z in np.linspace(0.6, 0.78, 8)])
    if not c.in_front(P).all():
        return np.zeros((0, 2), int)
    uv = np.round(c.project(P)).astype(int)
    W, H = c.size
    return uv[(uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)]


def test_distractors_move_in_the_take_not_in_the_plates(default, tmp_path_factory):
    """distractors=2, plate_distractors=1: outside the actor's silhouette, pixels change from
    frame to frame in the take (hardly in the default take); the take-only walkers' torsos are
    in the take and not in the plates (where those pixels hold still), the third walks in the
    plates; the actor's pixels and the ground truth are untouched."""
    t = take_of(tmp_path_factory, "distractors", distractors=2, plate_distractors=1)
    s = t["summary"]
    assert s["conditions"]["distractors"] == 2 and s["conditions"]["plate_distractors"] == 1
    assert [d["in_plates"] for d in s["distractors"]] == [False, False, True]
    with open(os.path.join(t["dir"], "gt", "joints.trc")) as f1, \
            open(os.path.join(default["dir"], "gt", "joints.trc")) as f2:
        assert f1.read() == f2.read()
    moving, moving0, in_plate = 0, 0, 0
    for c in t["cams"]:
        away = cv2.dilate(t["mask"][c.name].any(0).astype(np.uint8), np.ones((9, 9), np.uint8)) == 0
        v, v0, p = (np.stack([_grey(im) for im in x[c.name]]) for x in (t["video"], default["video"], t["plate"]))
        moving += int(((np.abs(np.diff(v, axis=0)) > 30).any(0) & away).sum())
        moving0 += int(((np.abs(np.diff(v0, axis=0)) > 30).any(0) & away).sum())
        in_plate += int(((np.abs(np.diff(p, axis=0)) > 30).any(0) & away).sum())
        # the actor is never hidden: his pixels are the default take's
        diff = np.abs(v - v0)[t["mask"][c.name]]
        assert np.mean(diff > 40) < 0.02, (c.name, np.mean(diff > 40))
    print(f"pixels changing between frames outside the actor: take {moving}, default take {moving0}, plates {in_plate}")
    assert moving > 200 and moving > 10 * max(moving0, 10) and in_plate > 30
    fps = s["fps"]
    for k, rec in enumerate(s["distractors"]):
        seen = []
        for c in t["cams"]:
            v = t["video"][c.name].astype(np.float32)
            p = t["plate"][c.name].astype(np.float32)
            bg = np.median(p, 0)
            if not rec["in_plates"]:
                # in the take, every frame: the torso differs from the plate, which holds still there
                for f in range(s["frames"]):
                    uv = _torso_pixels(c, rec, f / fps)
                    if len(uv) < 4 or t["mask"][c.name][f][uv[:, 1], uv[:, 0]].any():
                        continue
                    seen.append((float(np.median(np.linalg.norm(v[f] - bg, axis=-1)[uv[:, 1], uv[:, 0]])),
                                 float(np.abs(p - bg)[:, uv[:, 1], uv[:, 0]].max())))
            else:
                # in the plates, where the plates' time puts him; not there in the take
                for f in range(p.shape[0]):
                    uv = _torso_pixels(c, rec, rec["plate_time_s"] + f / fps)
                    if len(uv) < 4:
                        continue
                    seen.append((float(np.median(np.linalg.norm(p[f] - v[0], axis=-1)[uv[:, 1], uv[:, 0]])), 0.0))
        print(f"walker {k + 1} (in plates: {rec['in_plates']}): torso against the background (RGB distance), "
              f"and the plates' own change there, per camera and frame: {[(round(a), round(b)) for a, b in seen]}")
        assert seen and min(d for d, _ in seen) > 30
        assert all(still < 20 for _, still in seen)


def test_condition_keywords_and_bad_switches():
    assert T.condition_keywords("studio") == {}
    assert T.condition_keywords("dim+black+skin6") == {"lighting": "dim", "clothes": "black", "skin": 6}
    assert T.condition_keywords("distractors") == {"distractors": 2}
    assert T.condition_keywords("plate-distractors3+hard") == {"plate_distractors": 3, "lighting": "hard"}
    assert T.condition_keywords("blur") == {"shutter": 1 / 60} and T.condition_keywords("blur120") == {"shutter": 1 / 120}
    for name in ("dim+black+skin6", "hard+bare+skin2.5+distractors1+plate-distractors2", "white", "hard+blur",
                 "blur120"):
        assert T.condition_name(T.condition_keywords(name)) == name
    assert T.condition_name(T.condition_keywords("black+dim")) == "dim+black" and T.condition_name({}) == ""
    for bad in ("foggy", "dim+hard", "skin", "skinX", "distractorsX", "blur0", "blurX", "blur+blur30"):
        with pytest.raises(MocapInputError):
            T.condition_keywords(bad)
    for kw in ({"lighting": "night"}, {"clothes": "red"}, {"skin": 7}, {"distractors": -1}, {"distractors": 9}):
        with pytest.raises(MocapInputError):
            T.make_take("/nonexistent/x", **kw)
