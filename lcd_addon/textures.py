"""Blender images and materials for the texture bake: finding the target's texture, making
the baked image (never over a user's image), saving or packing it, and a material that
shows it on the source.

Images and materials the add-on makes carry the custom property ``lcd_baked`` (the source's
name; images also ``lcd_baked_from``, the target image's): a later bake of the same image
onto the same source reuses them, and nothing without the tags is ever written over.
"""

import os

import bpy

from .errors import AddonError

TAG = "lcd_baked"
FROM = "lcd_baked_from"
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tga", ".tif", ".tiff", ".exr", ".bmp", ".webp", ".hdr")


def _materials(obj):
    slots = list(obj.material_slots)
    active = obj.active_material
    mats = [active] if active is not None else []
    return mats + [s.material for s in slots if s.material is not None and s.material != active]


def _image_nodes(mat):
    if mat.node_tree is None:
        return []
    return [n for n in mat.node_tree.nodes if n.type == "TEX_IMAGE" and n.image is not None]


def _uv_of(node):
    """The UV map an image texture node reads (its Vector input's UV Map node), or ''."""
    vec = node.inputs.get("Vector")
    if vec is not None and vec.is_linked:
        src = vec.links[0].from_node
        if src.type == "UVMAP":
            return src.uv_map
    return ""


def target_image(obj):
    """The image of the target's base colour, and the UV map its node reads ('' = active).

    The image texture node linked to a Principled BSDF's Base Color in the target's
    materials (the active one first); failing that, the only image texture in them.

    Raises
    ------
    AddonError
        No image, or several and none on a base colour.
    """
    candidates = []
    for mat in _materials(obj):
        if mat.node_tree is None:
            continue
        for node in mat.node_tree.nodes:
            if node.type != "BSDF_PRINCIPLED":
                continue
            base = node.inputs.get("Base Color")
            if base is not None and base.is_linked:
                src = base.links[0].from_node
                if src.type == "TEX_IMAGE" and src.image is not None:
                    return src.image, _uv_of(src)
        candidates += _image_nodes(mat)
    images = {n.image.name: n for n in candidates}
    if len(images) == 1:
        node = next(iter(images.values()))
        return node.image, _uv_of(node)
    if not images:
        raise AddonError(f"target '{obj.name}' has no image texture in its materials; give the "
                         f"image to bake by name")
    raise AddonError(f"target '{obj.name}' has several image textures ({', '.join(sorted(images))}) "
                     f"and none on a base colour; give the image to bake by name")


def output_name(image, source):
    """``<target image>_on_<source>``, the image's Blender number (``.001``) and file
    extension dropped: ``Skin.png.001`` gives ``Skin_on_<source>``."""
    stem = image.name
    root, ext = os.path.splitext(stem)
    if ext[1:].isdigit():
        stem = root
    root, ext = os.path.splitext(stem)
    if ext.lower() in IMAGE_EXTENSIONS:
        stem = root
    return f"{stem}_on_{source.name}"


def baked_image(name, width, height, like, source):
    """The add-on's image of ``like`` baked for ``source`` (reused, resized), else a new one
    called ``name``; an image of that name that is not the add-on's is left alone (the new
    one gets a numbered name)."""
    ours = [i for i in bpy.data.images if i.get(TAG) == source.name and i.get(FROM) == like.name]
    ours.sort(key=lambda i: i.name != name)
    if ours:
        img = ours[0]
        # a fresh buffer of the right size (scale() needs the old pixels loaded, which they
        # need not be, e.g. after an undo step)
        img.source = "GENERATED"
        img.generated_width, img.generated_height = width, height
        img.use_generated_float = bool(like.is_float)
    else:
        img = bpy.data.images.new(name, width, height, alpha=True,
                                  float_buffer=bool(like.is_float))
        img[TAG] = source.name
        img[FROM] = like.name
    img.colorspace_settings.name = like.colorspace_settings.name
    img.alpha_mode = "STRAIGHT"
    return img


def png_path(name, image):
    """Where to save ``image`` as PNG beside the .blend: ``//<name>.png``, or with a number
    when that file exists and is not this image's own."""
    folder = bpy.path.abspath("//")
    own = bpy.path.abspath(image.filepath_raw) if image.filepath_raw else ""
    base = bpy.path.clean_name(name)
    for i in range(10000):
        path = os.path.join(folder, f"{base}{'' if i == 0 else f'_{i}'}.png")
        if not os.path.exists(path) or os.path.normpath(path) == os.path.normpath(own):
            return path
    raise AddonError(f"no free file name for '{name}' beside the .blend")


def save_or_pack(image, mode):
    """Save ``image`` as a PNG beside the .blend (``'FILE'``) or pack it (``'PACK'``)."""
    image.file_format = "PNG"
    if mode == "FILE":
        path = png_path(image.name, image)
        image.filepath_raw = path
        image.save()
        image.filepath = bpy.path.relpath(path)
        image.source = "FILE"
    else:
        image.pack()


def show_on(obj, image, uv_map):
    """A material reading ``image`` through ``uv_map``, shown on ``obj`` through object-linked
    material slots (the mesh's own materials stay assigned to the mesh data)."""
    mat = next((m for m in bpy.data.materials
                if m.get(TAG) == obj.name and m.get(FROM) == image.name), None)
    if mat is None:
        mat = bpy.data.materials.new(f"LCD_{image.name}")
        mat[TAG] = obj.name
        mat[FROM] = image.name
        if bpy.app.version < (5, 0, 0):        # node materials are the only kind from 5.0 on
            mat.use_nodes = True
        nodes, links = mat.node_tree.nodes, mat.node_tree.links
        bsdf = nodes.get("Principled BSDF")
        tex = nodes.new("ShaderNodeTexImage")
        uv = nodes.new("ShaderNodeUVMap")
        links.new(uv.outputs["UV"], tex.inputs["Vector"])
        links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
        links.new(tex.outputs["Alpha"], bsdf.inputs["Alpha"])
    for node in mat.node_tree.nodes:
        if node.type == "TEX_IMAGE":
            node.image = image
        elif node.type == "UVMAP":
            node.uv_map = uv_map
    if not obj.material_slots:
        obj.data.materials.append(None)
    for slot in obj.material_slots:
        slot.link = "OBJECT"
        slot.material = mat
    return mat
