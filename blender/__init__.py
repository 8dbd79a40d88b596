"""bpy-side helpers shared by operators: cameras, footage, armature, F-curves."""
