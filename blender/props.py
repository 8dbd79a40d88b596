"""Scene and object settings of the add-on (bpy PropertyGroups).

``scene.mocap`` (:class:`MocapSceneSettings`) holds the take-wide settings and the
figures the panels display; ``object.mocap`` (:class:`MocapObjectSettings`) holds, on each
rig camera, the footage bound to it (path and frame offset) so the tracker finds it.

On a retarget target armature, ``object.mocap.bone_pairs`` is its bone map, editable in the
panel (:class:`MocapBonePair` rows: source bone, target bone, align bone), saved with the rig.

``CLASSES`` are registered in order by the add-on's ``register()``; ``POINTERS`` lists the
``(bpy type, attribute, PropertyGroup)`` triples attached after registration.
"""
import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..core.pipeline import WORK_ACTOR_PX

RIG_COLLECTION = "Mocap Rig"


def _update_frame_offset(self, _context):
    """Keep the camera's background Movie Clip in sync with ``frame_offset``."""
    obj = self.id_data
    data = getattr(obj, "data", None)
    if data is None or not hasattr(data, "background_images"):
        return
    for bg in data.background_images:
        if bg.source == 'MOVIE_CLIP' and bg.clip is not None:
            bg.clip.frame_offset = self.frame_offset


class MocapBonePair(bpy.types.PropertyGroup):
    """One row of a retarget bone map (``core.retarget_maps`` rows)."""

    source: StringProperty(name="Source Bone", description="Bone of the tracked armature")
    target: StringProperty(name="Target Bone", description="Bone of this armature keyed with its motion")
    align: StringProperty(
        name="Align Bone",
        description="Bone whose rest direction is lined up with the source bone's (empty: the target "
                    "bone itself). A Rigify control is aligned on the ORG- bone it drives",
    )


#: bone maps the panel can fill the list from (blender.retarget.MAP_CHOICES)
RETARGET_MAP_ITEMS = (
    ("auto", "By Name", "Match bones by name (case, separators, sides, synonyms); a generated Rigify "
                        "rig is recognised and mapped onto its controls"),
    ("rigify", "Rigify", "A generated Rigify human: its FK and torso controls (the DEF- / ORG- bones of "
                         "a metarig or a rig named like one)"),
    ("mixamo", "Mixamo", "mixamorig: bones"),
    ("hanim", "H-Anim BVH", "The project's BVH skeleton (imported)"),
)


def _poll_retarget_target(self, obj):
    return obj.type == 'ARMATURE' and obj != getattr(self, "body_object", None) and not obj.get("mocap_body")


class MocapObjectSettings(bpy.types.PropertyGroup):
    """Per-object data.  On a rig camera: the footage bound to it.  On a retarget target
    armature: its bone map."""

    footage_path: StringProperty(
        name="Footage",
        description="Video file or image-sequence folder filmed by this camera",
        subtype='FILE_PATH',
        default="",
    )
    frame_offset: IntProperty(
        name="Frame Offset",
        description=("Sync offset, in frames: footage frame = scene frame - scene start "
                     "+ offset"),
        default=0,
        update=_update_frame_offset,
    )
    plate_path: StringProperty(
        name="Plate",
        description="Empty-room plate of this camera: a video or image-sequence folder of the room "
                    "without the actor, from the same camera and exposure (empty: <take>/plates/<same "
                    "file name> when the footage is in <take>/videos/, else none)",
        subtype='FILE_PATH',
        default="",
    )
    footage_frames: IntProperty(
        name="Footage Frames",
        description="Number of frames in the bound footage (0 when unknown)",
        default=0, min=0,
    )
    bone_pairs: CollectionProperty(
        type=MocapBonePair, name="Bone Map",
        description="Retarget bone map of this armature: when it has pairs, Retarget uses them",
    )
    bone_pairs_index: IntProperty(name="Active Pair", default=0, min=0)


class MocapSceneSettings(bpy.types.PropertyGroup):
    """Take-wide settings and last figures of the pipeline (``scene.mocap``)."""

    rig_collection: StringProperty(
        name="Rig Collection",
        description="Collection holding the calibrated rig cameras",
        default=RIG_COLLECTION,
    )
    calibration_path: StringProperty(
        name="Calibration",
        description="Calibration file the rig was last imported from",
        subtype='FILE_PATH',
        default="",
    )
    footage_fps: FloatProperty(
        name="Footage FPS",
        description="Frame rate of the imported footage (0 when none)",
        default=0.0, min=0.0,
    )
    footage_frames: IntProperty(
        name="Footage Frames",
        description="Number of frames common to all cameras' footage (0 when none)",
        default=0, min=0,
    )
    model_variant: EnumProperty(
        name="Body Model",
        description="Number of truncated-cone primitives of the body model",
        items=(
            ('17', "17 primitives", "Head, trunk and limbs"),
            ('24', "24 primitives", "Adds hands, feet and a finer trunk"),
        ),
        default='17',
    )
    frame_range_source: EnumProperty(
        name="Frame Range",
        description="Frames to track",
        items=(
            ('FOOTAGE', "Footage", "All frames of the imported footage"),
            ('SCENE', "Scene", "The scene's start / end frames"),
        ),
        default='FOOTAGE',
    )
    use_collisions: BoolProperty(
        name="Collisions",
        description="Push apart cones that interpenetrate (limbs crossing, arms along the torso)",
        default=True,
    )
    use_oriented_edges: BoolProperty(
        name="Oriented Edges",
        description="Refine every frame on edges filtered along the model's contours "
                    "(more accurate on hard takes, slower)",
        default=False,
    )
    use_particle_filters: BoolProperty(
        name="Hand / Foot / Head Filters",
        description="Colour particle filters on the hands, feet and head pull the model's limb ends",
        default=False,
    )
    use_limb_flips: BoolProperty(
        name="Mirror Hypotheses",
        description="After each frame's fit, also try each arm swung the other way and each elbow "
                    "bent the other way, and keep what explains the images better "
                    "(most of the fit's time; off is faster, and an arm seen swung the wrong way "
                    "from front and back cameras is then kept wrong)",
        default=True,
    )
    work_actor_px: IntProperty(
        name="Working Actor Height",
        description="Footage in which a 1.75 m actor at the rig's centre looks taller than this many "
                    "pixels is tracked on frames resized so that he is this tall: faster, less "
                    "accurate. 0: full resolution",
        default=WORK_ACTOR_PX, min=0, soft_min=150, soft_max=2000, subtype='PIXEL',
    )
    use_straighten: BoolProperty(
        name="Straighten Folded Arms",
        description="After each frame's fit, also try an elbow or arm folded far (past 30 degrees, "
                    "with no mirror within its bounds) nearly straight, and keep it if it explains "
                    "the images better: a forearm lost from the silhouettes folds into the trunk",
        default=True,
    )
    use_reinit: BoolProperty(
        name="Re-initialise When Lost",
        description="After 3 frames in a row flagged lost, find the actor again from the visual hull "
                    "and refit, so the take continues instead of drifting",
        default=True,
    )
    use_plates: BoolProperty(
        name="Use Plates",
        description="Tell the actor from the room by the cameras' empty-room plates. Off, or for a "
                    "camera without a plate: the room is learnt from the take itself (frames read "
                    "across the whole take before the first frame is tracked; an actor who never "
                    "leaves his spot stays in it) and the person segmenter, when it can run, finds "
                    "the actor",
        default=True,
    )
    use_model_prior: BoolProperty(
        name="Model Prior",
        description="Cut each frame's silhouettes around the body model's outline at its predicted "
                    "pose (grabCut), the plate's or segmenter's clear answers as sure labels: holds "
                    "noisy cameras, dark clothes and shadows; off: the background model alone",
        default=True,
    )
    use_floor_test: BoolProperty(
        name="Floor Test",
        description="Where a plate explains a pixel only as a shadow, ask the other cameras whether "
                    "its floor point is lit (a dark actor in shade: kept) or in the same shadow (a cast "
                    "shadow: dropped). Needs plates and the rig's floor at z = 0, Z up",
        default=True,
    )
    segmenter: EnumProperty(
        name="Person Segmenter",
        description="A learned person segmenter's mask as the silhouettes' foreground probability "
                    "(mediapipe, Python 3.11 Blenders)",
        items=(
            ('auto', "Auto", "Where a camera has no plate, when the segmenter can run"),
            ('on', "On", "Every camera (Track refuses to start where it cannot run)"),
            ('off', "Off", "Never: the plate, or the background learnt from the take"),
        ),
        default='auto',
    )
    refine_rig: EnumProperty(
        name="Refine Rig",
        description="Before tracking, check the calibration on the take's silhouettes (each camera's "
                    "silhouettes against the other cameras' visual hull) and track with the cameras that "
                    "disagree turned about their centres. The camera objects are not moved (Apply Refined "
                    "Rig does that)",
        items=(
            ('auto', "Auto", "Refine when a camera is off by more than 1% of the actor's height in its "
                             "images (as the command line does by default)"),
            ('check', "Check", "Measure and warn only: track with the calibration as given"),
            ('on', "On", "Always refine"),
            ('off', "Off", "No check: the calibration as given"),
        ),
        default='auto',
    )
    rig_check: StringProperty(
        name="Rig Check",
        description="The last Track's rig check (JSON: shift per camera, the rotations of a refined rig)",
        default="", options={'HIDDEN'},
    )
    use_sizing: BoolProperty(
        name="Size Girths",
        description="Scale the cone girths to the first frame's silhouettes before tracking",
        default=True,
    )
    body_object: PointerProperty(
        name="Body",
        description="Armature of the body model built for this take",
        type=bpy.types.Object,
    )
    initialised: BoolProperty(
        name="Initialised",
        description="The body pose has been initialised on the first frame",
        default=False,
    )
    last_residual: FloatProperty(
        name="Last Residual",
        description="RMS chamfer residual of the last tracked frame, pixels (negative: none)",
        default=-1.0,
    )
    tracked_frames: IntProperty(
        name="Tracked Frames",
        description="Number of frames tracked in the last run",
        default=0, min=0,
    )
    lost_frames: StringProperty(
        name="Lost Frames",
        description="Frames where tracking was lost in the last run, e.g. '12-15, 40'",
        default="",
    )
    retarget_target: PointerProperty(
        name="Target Armature",
        description="Armature to receive the tracked motion (Rigify, Mixamo, any humanoid)",
        type=bpy.types.Object, poll=_poll_retarget_target,
    )
    retarget_map: EnumProperty(
        name="Bone Map", description="Map to fill the target's bone list from", items=RETARGET_MAP_ITEMS,
        default="auto",
    )
    batch_manifest: StringProperty(
        name="Manifest",
        description="Batch manifest (TOML: [defaults], then one [[take]] table per take) whose takes "
                    "are tracked in the background, one process per take",
        subtype='FILE_PATH', default="",
    )
    batch_python: StringProperty(
        name="Batch Python",
        description="Python with the bpy module and dask[distributed] that runs the batch (this "
                    "add-on's development environment, .venv). Empty: the .venv beside the add-on, "
                    "else Blender itself when its Python has Dask",
        subtype='FILE_PATH', default="",
    )
    batch_workers: IntProperty(
        name="Workers", description="Takes tracked at the same time (0: one per core)", default=0, min=0,
    )


CLASSES = (
    MocapBonePair,
    MocapObjectSettings,
    MocapSceneSettings,
)

POINTERS = (
    (bpy.types.Scene, "mocap", MocapSceneSettings),
    (bpy.types.Object, "mocap", MocapObjectSettings),
)


def register_pointers():
    """Attach the PropertyGroups (call after registering ``CLASSES``)."""
    for owner, attr, group in POINTERS:
        setattr(owner, attr, bpy.props.PointerProperty(type=group))


def unregister_pointers():
    """Detach the PropertyGroups (call before unregistering ``CLASSES``)."""
    for owner, attr, _group in POINTERS:
        if hasattr(owner, attr):
            delattr(owner, attr)
