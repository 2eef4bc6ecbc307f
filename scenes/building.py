"""Small data-API helpers the scene builders share: whole scenes, meshes from bmesh, aiming cameras."""

import bpy
import bmesh


def _data_collection(data):
    for kind, collection in ((bpy.types.Mesh, bpy.data.meshes), (bpy.types.Camera, bpy.data.cameras),
                             (bpy.types.Light, bpy.data.lights)):
        if isinstance(data, kind):
            return collection
    return None


def remove_scene(name):
    """Remove a scene with its objects and their data that nothing else uses."""
    scene = bpy.data.scenes.get(name)
    if scene is None:
        return
    for obj in list(scene.collection.all_objects):
        data = obj.data
        bpy.data.objects.remove(obj)
        collection = _data_collection(data) if data is not None else None
        if collection is not None and data.users == 0:
            collection.remove(data)
    bpy.data.scenes.remove(scene)


def mesh_from_bmesh(name, build):
    """A mesh made by `build(bm)` (bmesh.ops calls) on a bmesh that already has a UV layer."""
    bm = bmesh.new()
    try:
        bm.loops.layers.uv.new("UVMap")  # calc_uvs fills an existing layer, it does not make one
        build(bm)
        mesh = bpy.data.meshes.new(name)
        bm.to_mesh(mesh)
    finally:
        bm.free()
    return mesh


def look_at(obj, target):
    """Point a camera or light (which look down their -Z) at `target`, +Y up."""
    direction = (target - obj.location)
    obj.rotation_euler = direction.to_track_quat('-Z', 'Y').to_euler()
