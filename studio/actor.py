"""The studio actor: a skinned, rigged human built procedurally (bpy).

The body is a skeleton edge-mesh turned into a closed surface by a Skin modifier (per-vertex
radii give the girth profile: calves, thighs, hips, waist, chest, neck), subdivided, applied, then
bound to an armature with automatic (heat) weights.  Head, mitten hands and shoes are separate
meshes rigidly bound to the head / hand / foot bones.  Clothing is a set of procedural materials
(skin, shirt with fabric noise or stripes, trousers, shoes, hair) chosen from the seed.

Conventions: metres, world Z up, the actor faces +Y (its right hand side is +X, its left -X),
feet on the floor z = 0, rest pose = A-pose (arms ``ActorParams.arm_angle`` degrees from the body).

Joint centres (see ``core/joints.py``): every TRC joint is the head of one bone
(``JOINT_BONES``) except ``sacroiliac``, the mid-point of the two hip joint centres.
"""
from dataclasses import asdict, dataclass

import numpy as np

import bpy

#: TRC joint -> bone whose head is that joint centre (sacroiliac is the mid-hip, computed)
JOINT_BONES = {
    "l_hip": "thigh.L", "r_hip": "thigh.R",
    "l_knee": "shin.L", "r_knee": "shin.R",
    "l_ankle": "foot.L", "r_ankle": "foot.R",
    "vc7": "neck", "skullbase": "head",
    "l_shoulder": "upperarm.L", "r_shoulder": "upperarm.R",
    "l_elbow": "forearm.L", "r_elbow": "forearm.R",
    "l_wrist": "hand.L", "r_wrist": "hand.R",
}

#: bone -> parent (the armature hierarchy; ``hips`` is the root, carrying root translation)
BONE_PARENTS = {
    "hips": None, "spine": "hips", "chest": "spine", "neck": "chest", "head": "neck",
    "clavicle.L": "chest", "upperarm.L": "clavicle.L", "forearm.L": "upperarm.L", "hand.L": "forearm.L",
    "clavicle.R": "chest", "upperarm.R": "clavicle.R", "forearm.R": "upperarm.R", "hand.R": "forearm.R",
    "thigh.L": "hips", "shin.L": "thigh.L", "foot.L": "shin.L",
    "thigh.R": "hips", "shin.R": "thigh.R", "foot.R": "shin.R",
}

_SKIN_TONES = [(0.80, 0.60, 0.48), (0.65, 0.45, 0.33), (0.45, 0.30, 0.20), (0.90, 0.72, 0.60),
               (0.55, 0.38, 0.26), (0.72, 0.52, 0.40)]
_SHIRT = [(0.75, 0.10, 0.10), (0.10, 0.35, 0.70), (0.15, 0.55, 0.25), (0.85, 0.65, 0.10),
          (0.55, 0.20, 0.60), (0.90, 0.45, 0.15), (0.20, 0.60, 0.65), (0.85, 0.85, 0.80)]
_TROUSERS = [(0.08, 0.10, 0.25), (0.15, 0.15, 0.15), (0.45, 0.38, 0.25), (0.25, 0.28, 0.35),
             (0.30, 0.15, 0.10)]
_SHOES = [(0.05, 0.05, 0.05), (0.85, 0.85, 0.85), (0.35, 0.20, 0.10), (0.60, 0.05, 0.05)]
_HAIR = [(0.05, 0.035, 0.02), (0.25, 0.15, 0.07), (0.55, 0.40, 0.20), (0.02, 0.02, 0.02)]

#: ``clothes=`` (make_materials, build_actor, make_take; None: the seeded colours): "black",
#: "dark_grey", "white" a plain top and trousers of that reflectance (shoes to match);
#: "floor" trousers of the floor's own material, "wall" a top of the walls' (both put on by
#: :func:`wear` once the room exists); "bare" a tank top and shorts, skin on the arms and
#: from mid-thigh down
CLOTHES = ("black", "dark_grey", "white", "floor", "wall", "bare")
#: diffuse reflectance (linear RGB) of the plain clothes
PLAIN_CLOTHES = {"black": (0.02, 0.02, 0.021), "dark_grey": (0.07, 0.07, 0.072), "white": (0.75, 0.75, 0.72)}
PLAIN_SPECULAR = 0.3      # Principled "Specular IOR Level" of the plain clothes (0.5: IOR 1.5)
_PLAIN_SHOES = {"black": (0.02, 0.02, 0.02), "dark_grey": (0.05, 0.05, 0.05), "white": (0.8, 0.8, 0.8)}
#: ``skin=`` 1..6: Fitzpatrick-like skin types I (very light) .. VI (very dark), approximate
#: diffuse reflectance in linear RGB (red ~0.65 down to ~0.15, blue ~0.38 down to ~0.04, as
#: measured skin spectra fall with melanin); a non-integer value interpolates
SKIN_TYPES = {1: (0.66, 0.48, 0.38), 2: (0.58, 0.40, 0.30), 3: (0.47, 0.31, 0.21),
              4: (0.35, 0.21, 0.13), 5: (0.23, 0.13, 0.08), 6: (0.14, 0.075, 0.045)}


def skin_albedo(skin):
    """Linear-RGB albedo of skin type ``skin`` (1..6, see :data:`SKIN_TYPES`)."""
    from ..core.errors import MocapInputError
    try:
        v = float(skin)
    except (TypeError, ValueError):
        raise MocapInputError(f"studio: skin {skin!r} is not a number 1..6") from None
    if not 1.0 <= v <= 6.0:
        raise MocapInputError(f"studio: skin {skin!r} outside 1..6 (Fitzpatrick-like types I..VI)")
    lo = min(int(np.floor(v)), 5)
    w = v - lo
    return (1 - w) * np.array(SKIN_TYPES[lo]) + w * np.array(SKIN_TYPES[lo + 1])


@dataclass
class ActorParams:
    """Actor proportions and look.

    height : stature in metres at ``leg_scale = 1`` (segment lengths follow anthropometric
             ratios of the height; ``leg_scale`` lengthens thigh + shank on top of it)
    girth : multiplies every radius of the body (1.0 = average build)
    arm_scale : multiplies upper arm, forearm and hand lengths
    leg_scale : multiplies thigh and shank lengths (the body is raised so the feet stay on z = 0)
    seed : chooses skin tone, clothing colours / pattern and noise offsets
    arm_angle : rest-pose angle between the arms and the body, degrees (A-pose)
    """
    height: float = 1.75
    girth: float = 1.0
    arm_scale: float = 1.0
    leg_scale: float = 1.0
    seed: int = 0
    arm_angle: float = 42.0

    def as_dict(self):
        return asdict(self)

    def validate(self):
        from ..core.errors import MocapInputError
        for k, lo, hi in (("height", 1.0, 2.3), ("girth", 0.6, 1.6), ("arm_scale", 0.7, 1.3),
                          ("leg_scale", 0.7, 1.3), ("arm_angle", 10.0, 80.0)):
            v = float(getattr(self, k))
            if not (lo <= v <= hi):
                raise MocapInputError(f"actor parameter {k}={v} outside [{lo}, {hi}]")


def rest_skeleton(p):
    """Rest-pose (A-pose) bone heads and tails in world metres.

    Returns dict bone -> (head (3,), tail (3,)).  Feet on z = 0, actor facing +Y.
    """
    H = float(p.height)
    ls, as_ = float(p.leg_scale), float(p.arm_scale)
    a = np.radians(p.arm_angle)
    ankle_z = 0.045 * H
    knee_z = ankle_z + (0.285 - 0.045) * H * ls
    hip_z = knee_z + (0.51 - 0.285) * H * ls
    up = hip_z - 0.51 * H                       # upper body offset caused by leg_scale
    b = {}
    b["hips"] = ((0, 0, hip_z), (0, 0, 0.60 * H + up))
    b["spine"] = ((0, 0, 0.60 * H + up), (0, -0.005 * H, 0.72 * H + up))
    b["chest"] = ((0, -0.005 * H, 0.72 * H + up), (0, -0.01 * H, 0.845 * H + up))
    b["neck"] = ((0, -0.01 * H, 0.845 * H + up), (0, 0.0, 0.905 * H + up))
    b["head"] = ((0, 0.0, 0.905 * H + up), (0, 0.0, 1.0 * H + up))
    for side, s in (("L", -1.0), ("R", 1.0)):   # actor's left is -X
        sh = np.array([s * 0.105 * H, -0.008 * H, 0.818 * H + up])
        b["clavicle." + side] = ((s * 0.018 * H, -0.008 * H, 0.818 * H + up), tuple(sh))
        d = np.array([s * np.sin(a), 0.0, -np.cos(a)])
        el = sh + d * 0.186 * H * as_
        # a slight natural elbow flexion (forearm 8 deg forward) keeps the rest pose relaxed
        d2 = np.array([s * np.sin(a) * np.cos(np.radians(8)), np.sin(np.radians(8)), -np.cos(a) * np.cos(np.radians(8))])
        d2 /= np.linalg.norm(d2)
        wr = el + d2 * 0.146 * H * as_
        b["upperarm." + side] = (tuple(sh), tuple(el))
        b["forearm." + side] = (tuple(el), tuple(wr))
        b["hand." + side] = (tuple(wr), tuple(wr + d2 * 0.108 * H * as_))
        hip = np.array([s * 0.052 * H, 0.0, hip_z])
        kn = np.array([s * 0.060 * H, 0.004 * H, knee_z])
        an = np.array([s * 0.064 * H, 0.0, ankle_z])
        b["thigh." + side] = (tuple(hip), tuple(kn))
        b["shin." + side] = (tuple(kn), tuple(an))
        b["foot." + side] = (tuple(an), (s * 0.070 * H, 0.105 * H, 0.012 * H))
    return {k: (np.array(h, float), np.array(t, float)) for k, (h, t) in b.items()}


def _skin_graph(p, bones):
    """Skeleton edge-mesh for the Skin modifier: vertices (V,3), edges, radii (V,2), vertex tags."""
    H, g = float(p.height), float(p.girth)
    verts, rad, tag, edges = [], [], [], []

    def add(pt, rx, ry, t):
        verts.append(np.asarray(pt, float))
        rad.append((1.15 * rx * H * g, 1.15 * ry * H * g))
        tag.append(t)
        return len(verts) - 1

    def chain(start, pts):
        prev = start
        for pt, rx, ry, t in pts:
            i = add(pt, rx, ry, t)
            edges.append((prev, i))
            prev = i
        return prev

    hip_z = bones["hips"][0][2]
    up = hip_z - 0.51 * float(p.height)
    z = lambda f: f * H + up  # noqa: E731
    pelvis = add((0, 0, z(0.50)), 0.090, 0.060, "trousers")
    waist = chain(pelvis, [((0, -0.003 * H, z(0.56)), 0.078, 0.055, "trousers"),
                           ((0, -0.005 * H, z(0.62)), 0.077, 0.052, "shirt")])
    chest = chain(waist, [((0, -0.006 * H, z(0.70)), 0.088, 0.060, "shirt"),
                          ((0, -0.008 * H, z(0.775)), 0.095, 0.062, "shirt")])
    chain(chest, [((0, -0.01 * H, z(0.84)), 0.036, 0.034, "skin"),
                  ((0, -0.004 * H, z(0.895)), 0.030, 0.031, "skin")])
    for side in ("L", "R"):
        sh_h, sh_t = bones["clavicle." + side]
        ua_h, ua_t = bones["upperarm." + side]
        fa_h, fa_t = bones["forearm." + side]
        s = np.sign(sh_t[0])
        ish = chain(chest, [((s * 0.070 * H, sh_t[1], sh_t[2] - 0.002 * H), 0.040, 0.038, "shirt"),
                            (ua_h + np.array([0, 0, -0.004 * H]), 0.033, 0.032, "shirt")])
        chain(ish, [(ua_h + 0.45 * (ua_t - ua_h), 0.028, 0.027, "sleeve"),
                    (ua_t, 0.021, 0.021, "forearm"),
                    (fa_h + 0.35 * (fa_t - fa_h), 0.022, 0.020, "forearm"),
                    (fa_t, 0.015, 0.013, "forearm")])
        th_h, th_t = bones["thigh." + side]
        sn_h, sn_t = bones["shin." + side]
        chain(pelvis, [(th_h + np.array([0, 0, -0.01 * H]), 0.052, 0.052, "trousers"),
                       (th_h + 0.45 * (th_t - th_h), 0.043, 0.044, "trousers"),
                       (th_t, 0.030, 0.031, "trousers"),
                       (sn_h + 0.30 * (sn_t - sn_h), 0.032, 0.034, "trousers"),
                       (sn_h + 0.75 * (sn_t - sn_h), 0.022, 0.023, "trousers"),
                       (sn_t + np.array([0, 0, 0.012 * H]), 0.019, 0.019, "trousers")])
    return np.array(verts), edges, np.array(rad), tag


def _set_principled(mat, **kw):
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    for k, v in kw.items():
        bsdf.inputs[k].default_value = v
    return bsdf


def _fabric_material(name, color, rng, stripes=False, scale=60.0, roughness=0.8):
    """Principled material whose base colour is ``color`` modulated by procedural fabric noise
    (and optional stripes); the noise offset comes from ``rng`` so seeds differ in texture."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    bsdf = _set_principled(mat, Roughness=roughness)
    coord = nt.nodes.new("ShaderNodeTexCoord")
    mapping = nt.nodes.new("ShaderNodeMapping")
    mapping.inputs["Location"].default_value = tuple(rng.uniform(-50, 50, 3))
    nt.links.new(coord.outputs["Object"], mapping.inputs["Vector"])
    noise = nt.nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = scale
    noise.inputs["Detail"].default_value = 2.0
    nt.links.new(mapping.outputs["Vector"], noise.inputs["Vector"])
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    c = np.asarray(color, float)
    ramp.color_ramp.elements[0].color = tuple(np.clip(c * 0.75, 0, 1)) + (1.0,)
    ramp.color_ramp.elements[1].color = tuple(np.clip(c * 1.15, 0, 1)) + (1.0,)
    nt.links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
    out = ramp.outputs["Color"]
    if stripes:
        wave = nt.nodes.new("ShaderNodeTexWave")
        wave.wave_type = "BANDS"
        wave.bands_direction = "Z"
        wave.inputs["Scale"].default_value = float(rng.uniform(4.0, 9.0))
        wave.inputs["Distortion"].default_value = 0.0
        nt.links.new(mapping.outputs["Vector"], wave.inputs["Vector"])
        ramp2 = nt.nodes.new("ShaderNodeValToRGB")
        ramp2.color_ramp.interpolation = "CONSTANT"
        ramp2.color_ramp.elements[1].position = 0.5
        sc = np.asarray(_SHIRT[int(rng.randint(len(_SHIRT)))], float) * 0.9
        ramp2.color_ramp.elements[0].color = (1.0, 1.0, 1.0, 1.0)
        ramp2.color_ramp.elements[1].color = (0.0, 0.0, 0.0, 1.0)
        nt.links.new(wave.outputs["Fac"], ramp2.inputs["Fac"])
        mix = nt.nodes.new("ShaderNodeMix")
        mix.data_type = "RGBA"
        mix.inputs["B"].default_value = tuple(sc) + (1.0,)
        nt.links.new(ramp2.outputs["Color"], mix.inputs["Factor"])
        nt.links.new(out, mix.inputs["A"])
        out = mix.outputs["Result"]
    nt.links.new(out, bsdf.inputs["Base Color"])
    return mat


def _plain_material(name, color, roughness=0.5):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    _set_principled(mat, **{"Base Color": tuple(color) + (1.0,), "Roughness": roughness})
    return mat


def make_materials(seed, clothes=None, skin=None):
    """Seeded clothing: dict role -> material, plus a dict describing the choices.

    ``clothes``: None (seeded colours) or one of :data:`CLOTHES`; ``skin``: None (a seeded
    tone) or a skin type 1..6 (:func:`skin_albedo`).  The seeded draws are made either way,
    so what neither replaces (hair, shoes, texture offsets) is the seed's."""
    if clothes is not None and clothes not in CLOTHES:
        from ..core.errors import MocapInputError
        raise MocapInputError(f"studio: unknown clothes {clothes!r}; choose one of {list(CLOTHES)}")
    rng = np.random.RandomState(int(seed) + 1000)
    skin_tone = np.array(_SKIN_TONES[rng.randint(len(_SKIN_TONES))]) * rng.uniform(0.92, 1.05)
    shirt = np.clip(np.array(_SHIRT[rng.randint(len(_SHIRT))]) * rng.uniform(0.85, 1.1), 0, 1)
    trousers = np.array(_TROUSERS[rng.randint(len(_TROUSERS))]) * rng.uniform(0.85, 1.15)
    shoes = _SHOES[rng.randint(len(_SHOES))]
    hair = _HAIR[rng.randint(len(_HAIR))]
    stripes = bool(rng.rand() < 0.4)
    long_sleeves = bool(rng.rand() < 0.5)
    skin = skin_tone if skin is None else skin_albedo(skin)
    if clothes in PLAIN_CLOTHES:
        shirt = trousers = np.array(PLAIN_CLOTHES[clothes])
        shoes, stripes = _PLAIN_SHOES[clothes], False
    elif clothes == "bare":
        long_sleeves = False
    mats = {
        "skin": _plain_material("studio_skin", np.clip(skin, 0, 1), 0.55),
        "shirt": _fabric_material("studio_shirt", shirt, rng, stripes=stripes, scale=float(rng.uniform(40, 90))),
        "trousers": _fabric_material("studio_trousers", np.clip(trousers, 0, 1), rng, scale=float(rng.uniform(60, 120))),
        "shoes": _plain_material("studio_shoes", shoes, 0.35),
        "hair": _fabric_material("studio_hair", hair, rng, scale=200.0, roughness=0.6),
    }
    look = {"skin": [round(float(x), 4) for x in skin], "shirt": [round(float(x), 4) for x in shirt],
            "trousers": [round(float(x), 4) for x in trousers], "shoes": list(shoes), "hair": list(hair),
            "stripes": stripes, "long_sleeves": long_sleeves}
    if clothes is not None:
        look["clothes"] = clothes
    if clothes in PLAIN_CLOTHES:              # matte cotton: a weaker coherent specular than smooth plastic
        for role in ("shirt", "trousers"):
            mats[role].node_tree.nodes.get("Principled BSDF").inputs["Specular IOR Level"].default_value = \
                PLAIN_SPECULAR
    return mats, look


def wear(built, role, material, look_name):
    """Dress the actor ``built`` (:func:`build_actor`'s dict) in a copy of ``material`` for
    ``role`` ("shirt" or "trousers"), e.g. the floor's material for the trousers.  The copy
    keeps the material's colours and texture (its texture coordinates are the actor's own).
    Records ``look_name`` in ``built["look"]``."""
    body = built["meshes"][0]
    slot = {"shirt": 1, "trousers": 2}[role]
    m = material.copy()
    m.name = "studio_" + role
    body.data.materials[slot] = m
    built["look"][role] = look_name
    return m


def _link(obj, collection):
    collection.objects.link(obj)
    return obj


def _build_armature(bones, collection):
    arm = bpy.data.armatures.new("studio_rig")
    obj = _link(bpy.data.objects.new("studio_actor_rig", arm), collection)
    with bpy.context.temp_override(active_object=obj, object=obj, selected_objects=[obj]):
        bpy.context.view_layer.objects.active = obj
        bpy.ops.object.mode_set(mode="EDIT")
        for name in BONE_PARENTS:              # dict order puts parents first
            eb = arm.edit_bones.new(name)
            eb.head, eb.tail = bones[name]
            eb.roll = 0.0
            par = BONE_PARENTS[name]
            if par is not None:
                eb.parent = arm.edit_bones[par]
                eb.use_connect = bool(np.allclose(bones[par][1], bones[name][0]))
        bpy.ops.object.mode_set(mode="OBJECT")
    for pb in obj.pose.bones:
        pb.rotation_mode = "XYZ"
    return obj


def _nearest_bone(points, bones, names):
    """Index into ``names`` of the bone segment nearest to each point (N,3)."""
    D = []
    for n in names:
        h, t = bones[n]
        d = t - h
        s = np.clip(((points - h) @ d) / (d @ d), 0.0, 1.0)
        D.append(np.linalg.norm(points - (h + s[:, None] * d), axis=1))
    return np.argmin(np.stack(D, 1), 1)


def _ellipsoid(name, collection, center, radii, mat_list, seg=24, rings=12):
    mesh = bpy.data.meshes.new(name)
    u = np.linspace(0, 2 * np.pi, seg, endpoint=False)
    v = np.linspace(0, np.pi, rings + 1)[1:-1]
    verts = [(0, 0, 1.0)] + [(np.sin(b) * np.cos(a), np.sin(b) * np.sin(a), np.cos(b)) for b in v for a in u] + [(0, 0, -1.0)]
    faces = [(0, 1 + (i + 1) % seg, 1 + i) for i in range(seg)]
    for r in range(rings - 2):
        o0, o1 = 1 + r * seg, 1 + (r + 1) * seg
        faces += [(o0 + i, o0 + (i + 1) % seg, o1 + (i + 1) % seg, o1 + i) for i in range(seg)]
    last = len(verts) - 1
    ob = 1 + (rings - 2) * seg
    faces += [(last, ob + i, ob + (i + 1) % seg) for i in range(seg)]
    V = np.array(verts) * np.asarray(radii) + np.asarray(center)
    mesh.from_pydata(V.tolist(), [], faces)
    for m in mat_list:
        mesh.materials.append(m)
    mesh.polygons.foreach_set("use_smooth", [True] * len(mesh.polygons))
    return _link(bpy.data.objects.new(name, mesh), collection)


def _box_mesh(name, collection, center, size, mat, subdiv=2, bend=None):
    """A subdivided (rounded) box: mitten hands and shoes."""
    mesh = bpy.data.meshes.new(name)
    c = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    mesh.from_pydata((c * np.asarray(size)).tolist(), [], faces)
    mesh.materials.append(mat)
    ob = _link(bpy.data.objects.new(name, mesh), collection)
    mod = ob.modifiers.new("sub", "SUBSURF")
    mod.levels = mod.render_levels = subdiv
    _apply_modifiers(ob)
    ob.data.polygons.foreach_set("use_smooth", [True] * len(ob.data.polygons))
    return ob


def _apply_modifiers(ob):
    dg = bpy.context.evaluated_depsgraph_get()
    ev = ob.evaluated_get(dg)
    new = bpy.data.meshes.new_from_object(ev)
    old = ob.data
    ob.modifiers.clear()
    ob.data = new
    bpy.data.meshes.remove(old)


def _orient_to_bone(ob, head, tail, local_offset):
    """Place a mesh built along +Y in bone space at the bone (Y along head->tail)."""
    from mathutils import Matrix, Vector
    y = Vector(tail - head).normalized()
    ref = Vector((0, 0, 1)) if abs(y.z) < 0.9 else Vector((1, 0, 0))
    x = y.cross(ref).normalized()
    z = x.cross(y)
    M = Matrix((x, y, z)).transposed().to_4x4()
    M.translation = Vector(head)
    ob.data.transform(Matrix.Translation(Vector(local_offset)))
    ob.data.transform(M)


def build_actor(params=None, collection=None, clothes=None, skin=None):
    """Build the rigged actor into ``collection`` (default: the scene's master collection);
    ``clothes``, ``skin``: see :func:`make_materials` (None: seeded).

    Returns dict with ``rig`` (armature object), ``meshes`` (list of mesh objects, the skinned
    body first), ``look`` (clothing choices), ``stature`` (top of head, metres), ``rest`` (rest
    skeleton dict) and ``weight_fallback_vertices`` (vertices heat weighting left unweighted).
    """
    p = params or ActorParams()
    p.validate()
    scene = bpy.context.scene
    collection = collection or scene.collection
    H, g = float(p.height), float(p.girth)
    bones = rest_skeleton(p)
    mats, look = make_materials(p.seed, clothes, skin)
    rig = _build_armature(bones, collection)

    # --- body: skeleton graph -> skin -> subsurf -> applied -------------------------------------
    V, E, R, tags = _skin_graph(p, bones)
    mesh = bpy.data.meshes.new("studio_body")
    mesh.from_pydata(V.tolist(), E, [])
    body = _link(bpy.data.objects.new("studio_actor_body", mesh), collection)
    skin_mod = body.modifiers.new("skin", "SKIN")
    skin_mod.use_smooth_shade = True
    skin_mod.branch_smoothing = 0.6
    sv = mesh.skin_vertices[0].data
    for i, r in enumerate(R):
        sv[i].radius = (float(r[0]), float(r[1]))
    sv[0].use_root = True
    sub = body.modifiers.new("sub", "SUBSURF")
    sub.levels = sub.render_levels = 2
    _apply_modifiers(body)
    for role in ("skin", "shirt", "trousers"):
        body.data.materials.append(mats[role])
    # material per face from the nearest bone (+ height for the shirt / trousers border)
    P = np.zeros(len(body.data.polygons) * 3)
    body.data.polygons.foreach_get("center", P)
    P = P.reshape(-1, 3)
    names = list(bones)
    nb = np.array(names)[_nearest_bone(P, bones, names)]
    waist_z = bones["hips"][0][2] + 0.07 * H
    idx = np.full(len(P), 1)                                    # shirt
    legs = np.isin(nb, ["thigh.L", "thigh.R", "shin.L", "shin.R", "foot.L", "foot.R"]) | (
        np.isin(nb, ["hips", "spine"]) & (P[:, 2] < waist_z))
    idx[legs] = 2
    idx[np.isin(nb, ["neck", "head"])] = 0
    bare = clothes == "bare"
    for side in ("L", "R"):
        if not look["long_sleeves"]:
            h, t = bones["upperarm." + side]
            s = ((P - h) @ (t - h)) / ((t - h) @ (t - h))
            idx[(nb == "upperarm." + side) & (s > (0.06 if bare else 0.5))] = 0   # tank top: bare shoulders
            idx[nb == "forearm." + side] = 0
        idx[nb == "hand." + side] = 0
        if bare:                                                       # shorts: bare from mid-thigh
            h, t = bones["thigh." + side]
            s = ((P - h) @ (t - h)) / ((t - h) @ (t - h))
            idx[(nb == "thigh." + side) & (s > 0.45)] = 0
            idx[np.isin(nb, ["shin." + side, "foot." + side])] = 0
    body.data.polygons.foreach_set("material_index", idx.tolist())
    body.data.polygons.foreach_set("use_smooth", [True] * len(P))

    # --- rigid parts: head (with hair), mitten hands, shoes --------------------------------------
    hh, ht = bones["head"]
    head_c = hh + np.array([0.0, 0.012 * H, 0.032 * H])
    head = _ellipsoid("studio_actor_head", collection, head_c, (0.046 * H, 0.056 * H, 0.064 * H),
                      [mats["skin"], mats["hair"]])
    Q = np.zeros(len(head.data.polygons) * 3)
    head.data.polygons.foreach_get("center", Q)
    Q = (Q.reshape(-1, 3) - head_c) / np.array([0.046, 0.056, 0.064]) / H
    hair = (Q[:, 2] > 0.35) | ((Q[:, 1] < -0.2) & (Q[:, 2] > -0.45))
    head.data.polygons.foreach_set("material_index", hair.astype(int).tolist())
    parts = [(head, "head")]
    for side in ("L", "R"):
        h, t = bones["hand." + side]
        L = np.linalg.norm(t - h)
        hand = _box_mesh("studio_actor_hand." + side, collection, (0, 0, 0),
                         (0.05 * H * g ** 0.5, L * 1.1, 0.03 * H * g ** 0.5), mats["skin"])
        _orient_to_bone(hand, h, t, (0, 0.45 * L, 0))
        parts.append((hand, "hand." + side))
        fh, ft = bones["foot." + side]
        shoe = _box_mesh("studio_actor_shoe." + side, collection, (0, 0, 0),
                         (0.058 * H, 0.165 * H, 0.05 * H), mats["shoes"])
        # shoe box in world axes: heel behind the ankle, sole on the floor
        shoe.data.transform(_translation(((fh[0] + ft[0]) / 2, fh[1] + 0.036 * H, 0.025 * H)))
        parts.append((shoe, "foot." + side))

    # --- skinning ---------------------------------------------------------------------------------
    fallback = bind_automatic(body, rig)
    for ob, bone in parts:
        vg = ob.vertex_groups.new(name=bone)
        vg.add(list(range(len(ob.data.vertices))), 1.0, "REPLACE")
        ob.parent = rig
        mod = ob.modifiers.new("armature", "ARMATURE")
        mod.object = rig
    top = float(head_c[2] + 0.064 * H)
    return {"rig": rig, "meshes": [body] + [ob for ob, _ in parts], "look": look,
            "stature": top, "rest": bones, "weight_fallback_vertices": int(fallback)}


def _translation(v):
    from mathutils import Matrix, Vector
    return Matrix.Translation(Vector(v))


def bind_automatic(body, rig):
    """Parent ``body`` to ``rig`` with automatic (bone heat) weights.

    Falls back to weights computed here from the distance to each deforming bone segment
    (w ~ 1/d^4, normalised) for any vertex that heat weighting left unweighted.
    Returns the number of vertices that needed the fallback.
    """
    for ob in bpy.context.view_layer.objects:
        ob.select_set(False)
    body.select_set(True)
    rig.select_set(True)
    bpy.context.view_layer.objects.active = rig
    with bpy.context.temp_override(active_object=rig, object=rig, selected_objects=[body, rig],
                                   selected_editable_objects=[body, rig]):
        bpy.ops.object.parent_set(type="ARMATURE_AUTO")
    body.select_set(False)
    rig.select_set(False)
    names = [b.name for b in rig.data.bones if b.use_deform]
    groups = {vg.index: vg.name for vg in body.vertex_groups}
    missing = [v.index for v in body.data.vertices
               if sum(ge.weight for ge in v.groups if ge.group in groups) < 1e-6]
    if missing:
        bones = {b.name: (np.array(b.head_local), np.array(b.tail_local)) for b in rig.data.bones}
        Pm = np.array([body.data.vertices[i].co for i in missing])
        D = []
        for n in names:
            h, t = bones[n]
            d = t - h
            s = np.clip(((Pm - h) @ d) / (d @ d), 0.0, 1.0)
            D.append(np.linalg.norm(Pm - (h + s[:, None] * d), axis=1))
        W = 1.0 / np.maximum(np.stack(D, 1), 1e-3) ** 4
        W /= W.sum(1, keepdims=True)
        for j, n in enumerate(names):
            vg = body.vertex_groups.get(n) or body.vertex_groups.new(name=n)
            for k, i in enumerate(missing):
                if W[k, j] > 0.01:
                    vg.add([i], float(W[k, j]), "REPLACE")
    if not any(m.type == "ARMATURE" for m in body.modifiers):
        mod = body.modifiers.new("armature", "ARMATURE")
        mod.object = rig
        body.parent = rig
    return len(missing)


def joint_positions(rig):
    """World joint centres of the evaluated (current frame) pose.

    Returns dict TRC joint name -> (3,) float array, metres, world frame.
    """
    M = np.array(rig.matrix_world)
    out = {}
    for j, b in JOINT_BONES.items():
        h = np.array(rig.pose.bones[b].head)
        out[j] = M[:3, :3] @ h + M[:3, 3]
    out["sacroiliac"] = 0.5 * (out["l_hip"] + out["r_hip"])
    return out
