"""Bone maps from the tracked armature onto other rigs (pure data + name matching, no bpy).

Source bones are those of ``blender.armature.BONE_NAMES`` (H-Anim joint names, the root is
``HumanoidRoot``).  A map is ``{source bone: (target candidate, ...)}``: the first candidate
present in the target armature is used, so one map serves a generated Rigify rig (``DEF-``
bones), its ``ORG-`` bones or the bare metarig.

Only the bones that carry a segment's orientation are mapped: for the gimbal-split limb
roots that is the twist bone (``l_shoulder_twist`` is the upper arm, ``l_hip_twist`` the
thigh), whose world orientation is the whole segment's.  Target bones left out of a map
(extra spine / neck bones, B-bone segments ``.001``, fingers, toes) keep their rest pose
relative to their parent.

``l_`` / ``.L`` / ``Left`` are all the actor's (character's) own left.
"""
import re

#: source bone -> the canonical part name used by the automatic matcher
CANONICAL = {
    "HumanoidRoot": ("hips", ""), "vl5": ("spine", ""), "vt10": ("chest", ""), "vc7": ("neck", ""),
    "skullbase": ("head", ""),
}
for _s, _S in (("l", "L"), ("r", "R")):
    CANONICAL.update({
        f"{_s}_sternoclavicular": ("clavicle", _S), f"{_s}_shoulder_twist": ("upperarm", _S),
        f"{_s}_elbow": ("forearm", _S), f"{_s}_wrist": ("hand", _S),
        f"{_s}_hip_twist": ("thigh", _S), f"{_s}_knee": ("shin", _S), f"{_s}_ankle": ("foot", _S),
    })


def _sided(fmt):
    out = {}
    for s, side in (("l", "L"), ("r", "R")):
        for src, tgt in fmt.items():
            out[src.format(s=s)] = tuple(t.format(s=s, S=side, side="Left" if side == "L" else "Right") for t in tgt)
    return out


def _rigify(*names):
    return tuple(p + n for n in names for p in ("DEF-", "ORG-", ""))


RIGIFY = {
    "HumanoidRoot": _rigify("spine"),
    "vl5": _rigify("spine.001"),
    "vt10": _rigify("spine.002", "spine.003"),
    "vc7": _rigify("spine.004"),
    "skullbase": _rigify("spine.006", "spine.005"),
}
RIGIFY.update(_sided({
    "{s}_sternoclavicular": _rigify("shoulder.{S}"),
    "{s}_shoulder_twist": _rigify("upper_arm.{S}"),
    "{s}_elbow": _rigify("forearm.{S}"),
    "{s}_wrist": _rigify("hand.{S}"),
    "{s}_hip_twist": _rigify("thigh.{S}"),
    "{s}_knee": _rigify("shin.{S}"),
    "{s}_ankle": _rigify("foot.{S}"),
}))

MIXAMO_PREFIXES = ("mixamorig:", "mixamorig1:", "mixamorig2:", "mixamorig_", "")


def _mixamo(name):
    return tuple(p + name for p in MIXAMO_PREFIXES)


MIXAMO = {
    "HumanoidRoot": _mixamo("Hips"),
    "vl5": _mixamo("Spine"),
    "vt10": _mixamo("Spine1") + _mixamo("Spine2"),
    "vc7": _mixamo("Neck"),
    "skullbase": _mixamo("Head"),
}
MIXAMO.update(_sided({
    "{s}_sternoclavicular": _mixamo("{side}Shoulder"),
    "{s}_shoulder_twist": _mixamo("{side}Arm"),
    "{s}_elbow": _mixamo("{side}ForeArm"),
    "{s}_wrist": _mixamo("{side}Hand"),
    "{s}_hip_twist": _mixamo("{side}UpLeg"),
    "{s}_knee": _mixamo("{side}Leg"),
    "{s}_ankle": _mixamo("{side}Foot"),
}))

#: the H-Anim BVH written by core.pipeline.bvh_arrays (and Blender's import of it)
HANIM = {"HumanoidRoot": ("HumanoidRoot",), "vl5": ("vl5",), "vt10": ("vt10",), "vc7": ("vc7",),
         "skullbase": ("skullbase",)}
HANIM.update(_sided({
    "{s}_sternoclavicular": ("{s}_sternoclavicular",), "{s}_shoulder_twist": ("{s}_shoulder",),
    "{s}_elbow": ("{s}_elbow",), "{s}_wrist": ("{s}_wrist",), "{s}_hip_twist": ("{s}_hip",),
    "{s}_knee": ("{s}_knee",), "{s}_ankle": ("{s}_ankle",),
}))

MAPS = {"rigify": RIGIFY, "mixamo": MIXAMO, "hanim": HANIM}


def resolve_map(table, target_bones):
    """``{source: target}`` for the first candidate of each source present in ``target_bones``."""
    names = set(target_bones)
    out = {}
    for src, cands in table.items():
        for c in cands:
            if c in names:
                out[src] = c
                break
    return out


# ------------------------------------------------------------------------------ automatic mapping
_PREFIX = re.compile(r"^(mixamorig\d*[:_]|def[-_]|org[-_]|mch[-_]|bip\d*[ _]?|b_|jnt_|bn_|"
                     r"cc_base_|armature[:_|])", re.I)
#: part synonyms (names after removing side tokens and separators, lower case)
SYNONYMS = {
    "hips": ("hips", "hip", "pelvis", "root", "humanoidroot", "sacroiliac", "cog"),
    "spine": ("spine", "abdomen", "waist", "torso", "lowerback", "spinelower", "vl5"),
    "chest": ("chest", "thorax", "upperchest", "spineupper", "upperback", "ribcage", "vt10"),
    "neck": ("neck", "vc7"),
    "head": ("head", "skull", "skullbase"),
    "clavicle": ("clavicle", "shoulder", "collar", "collarbone", "sternoclavicular"),
    "upperarm": ("upperarm", "arm", "uparm", "armupper", "bicep"),
    "forearm": ("forearm", "lowerarm", "loarm", "armlower", "elbow"),
    "hand": ("hand", "wrist"),
    "thigh": ("thigh", "upleg", "upperleg", "legupper", "femur"),
    "shin": ("shin", "calf", "leg", "lowerleg", "loleg", "leglower", "knee", "tibia"),
    "foot": ("foot", "ankle"),
}
_PART_OF = {syn: part for part, syns in SYNONYMS.items() for syn in syns}
_SIDE_TOKENS = {"l": "L", "left": "L", "r": "R", "right": "R"}


def normalise_name(name):
    """``(part, side, index)`` for a bone name, or ``(None, side, index)`` if not recognised.

    Lower-cases, drops known prefixes (``mixamorig:``, ``DEF-``, ``ORG-``, ``Bip01`` ...),
    splits on separators and camelCase, reads the side from tokens ``l/r/left/right``
    (``l_arm``, ``arm.L``, ``LeftArm``, ``Arm_R``) and a trailing number (``spine.001`` -> 1,
    ``Spine2`` -> 2) as the index; what remains, joined, is looked up in :data:`SYNONYMS`.
    side is "L", "R" or "".
    """
    n = _PREFIX.sub("", name.strip())
    n = _PREFIX.sub("", n)
    n = re.sub(r"([a-z])([A-Z])", r"\1 \2", n)
    n = re.sub(r"([A-Za-z])(\d)", r"\1 \2", n)
    toks = [t for t in re.split(r"[\s._\-:|]+", n.lower()) if t]
    side, index, rest = "", 0, []
    for t in toks:
        if t in _SIDE_TOKENS and not side:
            side = _SIDE_TOKENS[t]
        elif t.isdigit():
            index = int(t)
        else:
            rest.append(t)
    key = "".join(rest)
    part = _PART_OF.get(key)
    if part is None and key.startswith("upper") and key[5:] in ("arm", "leg"):
        part = "upperarm" if key.endswith("arm") else "thigh"
    if part == "hips" and key == "hip" and side:        # "l_hip" is a thigh joint, "Hip" the pelvis
        part = "thigh"
    if part == "clavicle" and side == "":
        part = None
    return part, side, index


def auto_map(target_bones, depth=None):
    """Automatic ``{source bone: target bone}`` from target bone names.

    target_bones: names in the target armature; depth: optional ``{name: depth in the
    hierarchy}`` used to order spine bones.  For each (part, side) the candidate with the
    lowest index (``upper_arm.L`` before ``upper_arm.L.001``) wins; spine bones without an
    explicit chest: the lowest-indexed is the abdomen, the second (of three or more; else the
    last) the chest, the bones above it following it rigidly.
    """
    found = {}
    spines = []
    for b in target_bones:
        part, side, idx = normalise_name(b)
        if part is None:
            continue
        if part == "spine":
            spines.append((idx, (depth or {}).get(b, 0), b))
        k = (part, side)
        if k not in found or idx < found[k][0]:
            found[k] = (idx, b)
    if spines and ("chest", "") not in found and len(spines) > 1:
        # the chain's thorax joint (T10) is about mid-back: the second spine bone of three or
        # more (Spine, *Spine1*, Spine2), the last of two
        spines.sort()
        found[("spine", "")] = (0, spines[0][2])
        found[("chest", "")] = (0, spines[1][2] if len(spines) > 2 else spines[-1][2])
    out = {}
    for src, k in CANONICAL.items():
        if k in found:
            out[src] = found[k][1]
    return out
