"""The studio room (bpy): textured floor, three textured walls, clutter, lights (LIGHTINGS).

Everything is procedural and seeded.  Clutter (boxes, a chair, a plant) is placed outside the
central capture area and never between a camera and the capture volume (cylinder of radius
``capture_radius`` around the capture centre, 0..2 m high), so the actor is never occluded.
World frame: metres, Z up, floor z = 0, capture centre at the origin.
"""
import numpy as np

import bpy

ROOM_HALF = 6.5          # walls at x = +-ROOM_HALF and y = +ROOM_HALF (the -Y side is open)
WALL_HEIGHT = 3.6

#: ``build_room(lighting=...)``: "studio" a sun 40-65 degrees up with soft shadows and a bright
#: sky; "dim" no sun, one warm ceiling lamp and a dark sky (images about 60-80 grey levels);
#: "hard" a low sharp sun (20-35 degrees up) casting long shadows, and a weak sky as fill
LIGHTINGS = ("studio", "dim", "hard")
HARD_ELEVATION_DEG = (20.0, 35.0)
HARD_SUN = 4.0           # W/m^2 (the studio's sun is 3)
HARD_FILL = 0.15         # world strength (the studio's is 0.8-1.1)
DIM_LAMP_W = 240.0       # W, over a floor of reflectance DIM_FLOOR_ALBEDO
DIM_FLOOR_ALBEDO = 0.33
DIM_SKY = 0.06


def _mat(name, nodes_fn):
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    nodes_fn(m.node_tree, m.node_tree.nodes.get("Principled BSDF"))
    return m


def _mapping(nt, rng, scale=1.0):
    coord = nt.nodes.new("ShaderNodeTexCoord")
    mp = nt.nodes.new("ShaderNodeMapping")
    mp.inputs["Location"].default_value = tuple(rng.uniform(-20, 20, 3))
    mp.inputs["Scale"].default_value = (scale, scale, scale)
    nt.links.new(coord.outputs["Object"], mp.inputs["Vector"])
    return mp


def floor_material(rng):
    """Tiles (brick texture with grout) or wood planks, with colour noise."""
    wood = bool(rng.rand() < 0.5)
    base = np.array([0.45, 0.30, 0.17]) if wood else rng.uniform(0.35, 0.75) * np.array([1.0, 0.97, 0.9])
    base = base * rng.uniform(0.8, 1.15)

    def build(nt, bsdf):
        mp = _mapping(nt, rng)
        br = nt.nodes.new("ShaderNodeTexBrick")
        if wood:
            br.inputs["Scale"].default_value = 1.0
            br.inputs["Brick Width"].default_value = 1.4
            br.inputs["Row Height"].default_value = 0.16
            br.inputs["Mortar Size"].default_value = 0.004
            br.offset = 0.37
        else:
            br.inputs["Scale"].default_value = 1.0
            br.inputs["Brick Width"].default_value = 0.5
            br.inputs["Row Height"].default_value = 0.5
            br.inputs["Mortar Size"].default_value = 0.012
            br.offset = 0.0
        c2 = np.clip(base * (0.7 if wood else 0.85), 0, 1)
        br.inputs["Color1"].default_value = tuple(np.clip(base, 0, 1)) + (1,)
        br.inputs["Color2"].default_value = tuple(c2) + (1,)
        br.inputs["Mortar"].default_value = (0.2, 0.18, 0.16, 1) if wood else (0.55, 0.55, 0.52, 1)
        nt.links.new(mp.outputs["Vector"], br.inputs["Vector"])
        noise = nt.nodes.new("ShaderNodeTexNoise")
        noise.inputs["Scale"].default_value = 6.0 if not wood else 3.0
        noise.inputs["Detail"].default_value = 2.0
        if wood:                                    # grain stretched along the planks
            sep = nt.nodes.new("ShaderNodeMapping")
            sep.inputs["Scale"].default_value = (0.15, 4.0, 1.0)
            nt.links.new(mp.outputs["Vector"], sep.inputs["Vector"])
            nt.links.new(sep.outputs["Vector"], noise.inputs["Vector"])
        else:
            nt.links.new(mp.outputs["Vector"], noise.inputs["Vector"])
        mix = nt.nodes.new("ShaderNodeMix")
        mix.data_type = "RGBA"
        mix.blend_type = "MULTIPLY"
        mix.inputs["Factor"].default_value = 0.5
        nt.links.new(br.outputs["Color"], mix.inputs["A"])
        nt.links.new(noise.outputs["Color"], mix.inputs["B"])
        nt.links.new(mix.outputs["Result"], bsdf.inputs["Base Color"])
        bsdf.inputs["Roughness"].default_value = 0.45 if wood else 0.3
    m = _mat("studio_floor", build)
    m["albedo"] = float(np.mean(np.clip(base, 0, 1)))      # its brightest bricks' (lighting "dim" meters it)
    return m, ("wood" if wood else "tiles")


def wall_material(rng):
    """Wallpaper: soft vertical stripes or plaster noise in a muted colour."""
    col = np.array([rng.uniform(0.45, 0.85), rng.uniform(0.45, 0.85), rng.uniform(0.45, 0.85)])
    col = 0.6 * col + 0.4 * col.mean()

    def build(nt, bsdf):
        mp = _mapping(nt, rng)
        noise = nt.nodes.new("ShaderNodeTexNoise")
        noise.inputs["Scale"].default_value = float(rng.uniform(2, 6))
        noise.inputs["Detail"].default_value = 2.0
        nt.links.new(mp.outputs["Vector"], noise.inputs["Vector"])
        wave = nt.nodes.new("ShaderNodeTexWave")
        wave.bands_direction = "X" if rng.rand() < 0.5 else "Y"
        wave.inputs["Scale"].default_value = float(rng.uniform(1.5, 4.0))
        nt.links.new(mp.outputs["Vector"], wave.inputs["Vector"])
        ramp = nt.nodes.new("ShaderNodeValToRGB")
        ramp.color_ramp.elements[0].color = tuple(np.clip(col * 0.8, 0, 1)) + (1,)
        ramp.color_ramp.elements[1].color = tuple(np.clip(col * 1.1, 0, 1)) + (1,)
        add = nt.nodes.new("ShaderNodeMath")
        add.operation = "MULTIPLY_ADD"
        add.inputs[1].default_value = 0.5
        nt.links.new(wave.outputs["Fac"], add.inputs[0])
        nt.links.new(noise.outputs["Fac"], add.inputs[2])
        nt.links.new(add.outputs["Value"], ramp.inputs["Fac"])
        nt.links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
        bsdf.inputs["Roughness"].default_value = 0.85
    return _mat("studio_wall", build)


def _plain(name, color, rough=0.6):
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    b = m.node_tree.nodes.get("Principled BSDF")
    b.inputs["Base Color"].default_value = tuple(np.clip(color, 0, 1)) + (1,)
    b.inputs["Roughness"].default_value = rough
    return m


def _mesh_object(name, verts, faces, mat, coll):
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(v) for v in verts], [], faces)
    me.materials.append(mat)
    ob = bpy.data.objects.new(name, me)
    coll.objects.link(ob)
    return ob


def _box(name, center, size, mat, coll, yaw=0.0):
    c = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]) * np.asarray(size)
    cz, sz = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    V = c @ Rz.T + np.asarray(center)
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return _mesh_object(name, V, faces, mat, coll)


def _chair(pos, yaw, mat, coll):
    """Seat, four legs and a backrest (boxes), about 0.45 x 0.45 m, seat 0.45 m, back 0.9 m."""
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])

    def at(dx, dy):
        return np.r_[np.asarray(pos[:2]) + R @ np.array([dx, dy]), 0.0]
    obs = [_box("studio_chair_seat", at(0, 0) + [0, 0, 0.45], (0.45, 0.45, 0.04), mat, coll, yaw)]
    for i, (dx, dy) in enumerate(((-0.2, -0.2), (0.2, -0.2), (-0.2, 0.2), (0.2, 0.2))):
        obs.append(_box(f"studio_chair_leg{i}", at(dx, dy) + [0, 0, 0.215], (0.035, 0.035, 0.43), mat, coll, yaw))
    obs.append(_box("studio_chair_back", at(0, -0.21) + [0, 0, 0.69], (0.45, 0.03, 0.45), mat, coll, yaw))
    return obs


def _blob(name, center, radius, mat, coll, rng, n_sub=2):
    """A lumpy ico-sphere (plant foliage)."""
    import bmesh
    bm = bmesh.new()
    bmesh.ops.create_icosphere(bm, subdivisions=n_sub, radius=1.0)
    for v in bm.verts:
        v.co *= radius * (1.0 + 0.18 * (rng.rand() - 0.5))
    me = bpy.data.meshes.new(name)
    bm.to_mesh(me)
    bm.free()
    me.materials.append(mat)
    ob = bpy.data.objects.new(name, me)
    ob.location = tuple(center)
    coll.objects.link(ob)
    return ob


def _plant(pos, rng, coll):
    pot = _plain("studio_pot", np.array([0.55, 0.25, 0.12]) * rng.uniform(0.8, 1.2), 0.7)
    leaf = _plain("studio_leaf", np.array([0.08, 0.35, 0.08]) * rng.uniform(0.8, 1.3), 0.5)
    obs = [_box("studio_plant_pot", np.r_[pos[:2], 0.18], (0.3, 0.3, 0.36), pot, coll)]
    for i in range(5):
        c = np.r_[pos[:2] + rng.uniform(-0.15, 0.15, 2), rng.uniform(0.5, 0.95)]
        obs.append(_blob(f"studio_plant_leaf{i}", c, rng.uniform(0.13, 0.22), leaf, coll, rng))
    return obs


def _occludes(center, radius, cam_centers, capture_radius, capture_center):
    """True if a sphere (center, radius) cuts a segment from a camera to the capture volume,
    or is closer than 0.8 m to a camera."""
    cc = np.asarray(capture_center, float)
    ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    pts = [cc + [0, 0, z] for z in (0.0, 1.0, 2.0)]
    pts += [cc + [capture_radius * np.cos(a), capture_radius * np.sin(a), z] for a in ang for z in (0.0, 1.0, 2.0)]
    for C in cam_centers:
        C = np.asarray(C, float)
        if np.linalg.norm((center - C)[:2]) < radius + 0.8:
            return True
        for P in pts:
            d = P - C
            s = np.clip((center - C) @ d / (d @ d), 0, 1)
            if np.linalg.norm(C + s * d - center) < radius + 0.05:
                return True
    return False


def build_room(seed=0, cam_centers=(), capture_radius=1.3, capture_center=(0.0, 0.0, 0.0), collection=None,
               sun_strength=3.0, lighting="studio"):
    """Build floor, walls, clutter and lights into ``collection`` (default: a new 'Studio Room').

    ``cam_centers``: camera centres (3,) in metres, used to keep clutter out of their view of
    the capture volume.  ``lighting``: one of :data:`LIGHTINGS`.  Returns a dict describing the
    room (floor kind, clutter positions, sun direction, and what ``lighting`` set when it is not
    "studio").  The floor, walls and clutter are the same for every lighting.
    """
    if lighting not in LIGHTINGS:
        from ..core.errors import MocapInputError
        raise MocapInputError(f"studio: unknown lighting {lighting!r}; choose one of {list(LIGHTINGS)}")
    rng = np.random.RandomState(int(seed) + 7)
    scene = bpy.context.scene
    if collection is None:
        collection = bpy.data.collections.new("Studio Room")
        scene.collection.children.link(collection)
    h, H = ROOM_HALF, WALL_HEIGHT
    fmat, fkind = floor_material(rng)
    _mesh_object("studio_floor", [(-h, -h, 0), (h, -h, 0), (h, h, 0), (-h, h, 0)], [(0, 1, 2, 3)], fmat, collection)
    wmat = wall_material(rng)
    _mesh_object("studio_wall_back", [(-h, h, 0), (h, h, 0), (h, h, H), (-h, h, H)], [(0, 1, 2, 3)], wmat, collection)
    _mesh_object("studio_wall_left", [(-h, -h, 0), (-h, h, 0), (-h, h, H), (-h, -h, H)], [(0, 1, 2, 3)], wmat, collection)
    _mesh_object("studio_wall_right", [(h, h, 0), (h, -h, 0), (h, -h, H), (h, h, H)], [(0, 1, 2, 3)], wmat, collection)

    clutter = []
    cams = [np.asarray(c, float) for c in cam_centers]

    def place(radius):
        for _ in range(200):
            r = rng.uniform(capture_radius + 1.0, h - 0.6)
            a = rng.uniform(0, 2 * np.pi)
            c = np.array([r * np.cos(a), r * np.sin(a), radius])
            if abs(c[0]) > h - radius or abs(c[1]) > h - radius:
                continue
            if any(np.linalg.norm((c - q)[:2]) < radius + qr + 0.2 for q, qr in clutter):
                continue
            if not _occludes(c, radius, cams, capture_radius, capture_center):
                clutter.append((c, radius))
                return c
        return None
    items = []
    for i in range(int(rng.randint(2, 4))):
        s = rng.uniform(0.3, 0.6, 3)
        c = place(0.5 * np.linalg.norm(s))
        if c is not None:
            col = np.array([0.6, 0.45, 0.3]) * rng.uniform(0.7, 1.2) if rng.rand() < 0.7 else rng.uniform(0.2, 0.8, 3)
            _box(f"studio_box{i}", (c[0], c[1], s[2] / 2), s, _plain(f"studio_box{i}", col, 0.8), collection,
                 rng.uniform(0, np.pi))
            items.append({"kind": "box", "at": [round(float(v), 3) for v in c[:2]]})
    c = place(0.62)
    if c is not None:
        _chair(c, rng.uniform(0, 2 * np.pi), _plain("studio_chair", rng.uniform(0.1, 0.6, 3), 0.5), collection)
        items.append({"kind": "chair", "at": [round(float(v), 3) for v in c[:2]]})
    c = place(0.55)
    if c is not None:
        _plant(c, rng, collection)
        items.append({"kind": "plant", "at": [round(float(v), 3) for v in c[:2]]})

    # lights: a sun with soft shadows + a warm/cool world (drawn for every lighting, so the
    # room's rng stays in step; "dim" and "hard" then change them from their own rng)
    sun = bpy.data.lights.new("studio_sun", "SUN")
    sun.energy = float(sun_strength * rng.uniform(0.85, 1.15))
    sun.angle = np.radians(rng.uniform(3, 8))
    sun.color = tuple(np.clip(1 - rng.uniform(0, 0.12, 3), 0, 1))
    so = bpy.data.objects.new("studio_sun", sun)
    elev, azim = np.radians(rng.uniform(40, 65)), rng.uniform(0, 2 * np.pi)
    world = bpy.data.worlds.new("studio_world")
    world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    bg.inputs["Color"].default_value = tuple(np.r_[0.6 + rng.uniform(-0.1, 0.1, 3), 1.0])
    bg.inputs["Strength"].default_value = float(rng.uniform(0.8, 1.1))
    scene.world = world
    lights = _lighting(lighting, int(seed), sun, bg, capture_center, collection, fmat["albedo"])
    if lighting == "hard":
        elev, azim = np.radians(lights["sun_elevation_deg"]), np.radians(lights["sun_azimuth_deg"])
    so.rotation_euler = (np.pi / 2 - elev, 0.0, azim)
    if lighting == "dim":
        bpy.data.objects.remove(so)          # no sun: the ceiling lamp and a dark sky only
        bpy.data.lights.remove(sun)
    else:
        collection.objects.link(so)
    sun_on = lighting != "dim"
    out = {"floor": fkind, "clutter": items,
           "sun_elevation_deg": round(float(np.degrees(elev)), 2) if sun_on else None,
           "sun_azimuth_deg": round(float(np.degrees(azim)), 2) if sun_on else None, "collection": collection.name}
    if lighting != "studio":
        out["lighting"] = lights
    return out


def sun_direction(elevation_deg, azimuth_deg):
    """Unit vector along which the room's sun light travels (world frame, pointing down), from
    the ``sun_elevation_deg`` / ``sun_azimuth_deg`` that :func:`build_room` returns."""
    e, a = np.radians(float(elevation_deg)), np.radians(float(azimuth_deg))
    return np.array([-np.sin(a) * np.cos(e), np.cos(a) * np.cos(e), -np.sin(e)])


def _lighting(lighting, seed, sun, bg, capture_center, collection, floor_albedo=DIM_FLOOR_ALBEDO):
    """Change the studio's sun and world for ``lighting`` (see :data:`LIGHTINGS`); returns
    what was set (recorded in take.json).  ``floor_albedo``: the floor's reflectance, which
    sets the dim lamp's power (as a camera's exposure would follow the room's brightness)."""
    if lighting == "studio":
        return {"name": "studio"}
    rng = np.random.RandomState(seed + 8)
    if lighting == "hard":
        # a low late-afternoon sun through the room's open (-Y) side: sun-sized disc (sharp
        # shadows), 20-35 degrees up, within 20 degrees of +Y so the side walls' shadows stay
        # clear of the capture area; the sky (the world) is the weak fill
        elev = rng.uniform(*HARD_ELEVATION_DEG)
        azim = rng.uniform(-20.0, 20.0)
        sun.energy = float(HARD_SUN * rng.uniform(0.9, 1.1))
        sun.angle = np.radians(0.53)
        sun.color = (1.0, 0.9, 0.78)
        bg.inputs["Strength"].default_value = float(HARD_FILL * rng.uniform(0.9, 1.1))
        return {"name": "hard", "sun_energy": round(sun.energy, 3), "sun_angle_deg": 0.53,
                "sun_elevation_deg": round(float(elev), 2), "sun_azimuth_deg": round(float(azim), 2),
                "world_strength": round(bg.inputs["Strength"].default_value, 3)}
    # dim: one warm ceiling lamp over the capture area, a dark evening sky through the open side;
    # its power follows the floor's reflectance half-way, so that dark and light floors both give
    # images of about 60-80 grey levels
    lamp = bpy.data.lights.new("studio_lamp", "POINT")
    lamp.energy = float(DIM_LAMP_W * np.sqrt(DIM_FLOOR_ALBEDO / floor_albedo) * rng.uniform(0.95, 1.05))
    lamp.shadow_soft_size = 0.12
    lamp.color = (1.0, 0.78, 0.55)
    lo = bpy.data.objects.new("studio_lamp", lamp)
    cc = np.asarray(capture_center, float)
    at = (cc[0] + rng.uniform(-0.5, 0.5), cc[1] + rng.uniform(-0.5, 0.5), WALL_HEIGHT - 0.4)
    lo.location = at
    collection.objects.link(lo)
    bg.inputs["Strength"].default_value = float(DIM_SKY * rng.uniform(0.9, 1.1))
    return {"name": "dim", "lamp_watts": round(lamp.energy, 2), "lamp_at": [round(float(v), 3) for v in at],
            "world_strength": round(bg.inputs["Strength"].default_value, 3)}
