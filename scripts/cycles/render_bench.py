"""Path-traced frames of the bench camera's top-down view of the centrifuge rotor.

Run headless with Blender's own Python (Debian's blender 3.4 has Cycles on the CPU):

    blender -b --factory-startup -P scripts/cycles/render_bench.py -- \
        --out DIR --seed S --n N [--samples K] [--threads T] [--first F]

It writes DIR/frame_NNNN.jpg (JPEG quality 92) and DIR/frame_NNNN.json (the truth, in the
format labrun's evaluator reads, with "family": "cycles"). Every scene is built here
procedurally: no external assets, nothing downloaded. Frame k of seed S is a pure function
of (S, k), so any single frame can be re-rendered with --first k --n 1.

Frames. labrun's gantry frame has image +u along gantry +X and image +v along gantry +Y. A
Blender camera looking down world -Z has image-up along world +Y, so the scene is built in
Blender coordinates with blender_y = -(gantry_y - 150) and blender_x = gantry_x - 150: the
world origin is the rotor axis on the bucket-opening plane, 1 Blender unit is 1 m, and a
gantry angle a (counter-clockwise from +X, in the image seen as clockwise) is the Blender
angle -a. The truth is written in gantry and pixel terms with labrun's pinhole formula and
checked against Blender's own projection of every bucket centre.

Pixel convention. labrun (and OpenCV) put pixel centres at integer coordinates; Blender's
raster places pixel i over [i, i+1). The camera is shifted by half a pixel so that the
optical axis falls on pixel-centre coordinate (640, 360), which is what cx = 640, cy = 360
mean to labrun; the check compares labrun's formula with Blender's projection minus 0.5 px.
"""

import argparse
import json
import math
import os
import random
import sys
import time

import bmesh
import bpy
from bpy_extras.object_utils import world_to_camera_view
from mathutils import Matrix, Vector

MM = 0.001  # metres per mm

# Reference geometry (benchtop; see the truth-format brief).
WIDTH, HEIGHT = 1280, 720
FX = 1420.0
CX, CY = 640.0, 360.0
SENSOR_MM = 36.0
LENS_MM = FX * SENSOR_MM / WIDTH
CAPTURE_H = 250.0
AXIS = (150.0, 150.0)
BUCKET_R = 40.0
HOLE_R = 5.5
N_BUCKETS = 2
YAW_DEG = 0.0
COLORS = ["red", "orange", "yellow", "green", "blue", "purple", "pink", "clear"]
TOLERANCE_PX = 0.05

# Linear base colours of the named cap plastics.
CAP_RGB = {
    "red": (0.62, 0.015, 0.02),
    "orange": (0.90, 0.20, 0.012),
    "yellow": (0.88, 0.66, 0.02),
    "green": (0.03, 0.42, 0.07),
    "blue": (0.015, 0.10, 0.62),
    "purple": (0.24, 0.03, 0.46),
    "pink": (0.92, 0.22, 0.42),
}


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    p = argparse.ArgumentParser(prog="render_bench.py")
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--n", type=int, required=True)
    p.add_argument("--first", type=int, default=0, help="index of the first frame")
    p.add_argument("--samples", type=int, default=12)
    p.add_argument("--threads", type=int, default=1, help="0: all cores")
    p.add_argument("--preview", type=int, default=100,
                   help="resolution percentage, for a quick look only (the truth is for 100)")
    return p.parse_args(argv)


# ---------------------------------------------------------------------------------------
# Geometry helpers (all sizes in mm, converted to metres on the way into Blender)


def new_object(name, bm, mat, parent=None, smooth=None):
    me = bpy.data.meshes.new(name)
    bm.to_mesh(me)
    bm.free()
    if smooth is not None:
        for poly in me.polygons:
            poly.use_smooth = True
        me.use_auto_smooth = True
        me.auto_smooth_angle = math.radians(smooth)
    if mat is not None:
        me.materials.append(mat)
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    if parent is not None:
        ob.parent = parent
    return ob


def lathe_bm(profile, seg=64, at=(0.0, 0.0, 0.0)):
    """A closed solid of revolution about +Z from a profile of (r, z) mm that either starts and
    ends on the axis (r = 0) or is a closed loop off it (a ring). Returns a bmesh in metres."""
    bm = bmesh.new()
    rings = []
    for r, z in profile:
        if r <= 1e-9:
            rings.append([bm.verts.new(((at[0]) * MM, at[1] * MM, (at[2] + z) * MM))])
        else:
            rings.append(
                [
                    bm.verts.new(
                        (
                            (at[0] + r * math.cos(2 * math.pi * k / seg)) * MM,
                            (at[1] + r * math.sin(2 * math.pi * k / seg)) * MM,
                            (at[2] + z) * MM,
                        )
                    )
                    for k in range(seg)
                ]
            )
    pairs = list(zip(rings, rings[1:]))
    if len(rings[0]) > 1 and len(rings[-1]) > 1:
        pairs.append((rings[-1], rings[0]))  # a closed loop off the axis: a ring solid
    for a, b in pairs:
        for k in range(seg):
            if len(a) == 1 and len(b) == 1:
                continue
            if len(a) == 1:
                face = [a[0], b[k], b[(k + 1) % seg]]
            elif len(b) == 1:
                face = [a[k], a[(k + 1) % seg], b[0]]
            else:
                face = [a[k], a[(k + 1) % seg], b[(k + 1) % seg], b[k]]
            try:
                bm.faces.new(face)
            except ValueError:
                pass
    bmesh.ops.remove_doubles(bm, verts=bm.verts, dist=1e-7)
    bmesh.ops.recalc_face_normals(bm, faces=bm.faces)
    return bm


def prism_bm(outline, z0, z1):
    """A straight prism from a closed 2D outline of (x, y) mm between heights z0 and z1."""
    bm = bmesh.new()
    lo = [bm.verts.new((x * MM, y * MM, z0 * MM)) for x, y in outline]
    hi = [bm.verts.new((x * MM, y * MM, z1 * MM)) for x, y in outline]
    n = len(outline)
    bm.faces.new(lo[::-1])
    bm.faces.new(hi)
    for k in range(n):
        bm.faces.new([lo[k], lo[(k + 1) % n], hi[(k + 1) % n], hi[k]])
    bmesh.ops.recalc_face_normals(bm, faces=bm.faces)
    return bm


def box_bm(cx, cy, z0, sx, sy, z1):
    hx, hy = sx / 2, sy / 2
    return prism_bm(
        [(cx - hx, cy - hy), (cx + hx, cy - hy), (cx + hx, cy + hy), (cx - hx, cy + hy)], z0, z1
    )


def rounded_rect(hx, hy, r, seg=8):
    pts = []
    for cx, cy, a0 in ((hx - r, hy - r, 0), (-hx + r, hy - r, 90), (-hx + r, -hy + r, 180), (hx - r, -hy + r, 270)):
        for k in range(seg + 1):
            a = math.radians(a0 + 90.0 * k / seg)
            pts.append((cx + r * math.cos(a), cy + r * math.sin(a)))
    return pts


def circle(r, seg=64, cx=0.0, cy=0.0):
    return [(cx + r * math.cos(2 * math.pi * k / seg), cy + r * math.sin(2 * math.pi * k / seg)) for k in range(seg)]


def paint_bore(ob, cx, r, mat):
    """Gives the faces inside radius r of local (cx, 0) and below the opening a second
    material: the inside of a bore is matte and dark, as turned and anodised bores are."""
    me = ob.data
    me.materials.append(mat)
    for poly in me.polygons:
        c = poly.center
        if math.hypot(c.x / MM - cx, c.y / MM) < r + 0.05 and c.z / MM < -0.2:
            poly.material_index = len(me.materials) - 1


def add_modifier_bevel(ob, width_mm, segments=2, angle=40):
    m = ob.modifiers.new("bevel", "BEVEL")
    m.width = width_mm * MM
    m.segments = segments
    m.limit_method = "ANGLE"
    m.angle_limit = math.radians(angle)
    m.harden_normals = False
    return m


def cut(ob, cutter, solver="EXACT"):
    """Boolean difference, applied, the cutter removed."""
    m = ob.modifiers.new("cut", "BOOLEAN")
    m.operation = "DIFFERENCE"
    m.solver = solver
    m.object = cutter
    bpy.context.view_layer.objects.active = ob
    dg = bpy.context.evaluated_depsgraph_get()
    ev = ob.evaluated_get(dg)
    me = bpy.data.meshes.new_from_object(ev)
    ob.modifiers.remove(m)
    old = ob.data
    ob.data = me
    bpy.data.meshes.remove(old)
    bpy.data.objects.remove(cutter)
    return ob


# ---------------------------------------------------------------------------------------
# Materials


def principled(name, color, rough, metallic=0.0, transmission=0.0, ior=1.45, specular=0.5,
               clearcoat=0.0, bump=0.0, bump_scale=400.0, alpha_tint=None):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    b = nt.nodes["Principled BSDF"]
    b.inputs["Base Color"].default_value = (*color, 1.0)
    b.inputs["Roughness"].default_value = rough
    b.inputs["Metallic"].default_value = metallic
    b.inputs["Transmission"].default_value = transmission
    b.inputs["IOR"].default_value = ior
    b.inputs["Specular"].default_value = specular
    b.inputs["Clearcoat"].default_value = clearcoat
    if bump > 0:
        tex = nt.nodes.new("ShaderNodeTexNoise")
        tex.inputs["Scale"].default_value = bump_scale
        tex.inputs["Detail"].default_value = 4.0
        bn = nt.nodes.new("ShaderNodeBump")
        bn.inputs["Strength"].default_value = bump
        bn.inputs["Distance"].default_value = 0.0002
        nt.links.new(tex.outputs["Fac"], bn.inputs["Height"])
        nt.links.new(bn.outputs["Normal"], b.inputs["Normal"])
        # A little roughness variation too: real surfaces are not uniform.
        mr = nt.nodes.new("ShaderNodeMapRange")
        mr.inputs["To Min"].default_value = rough * 0.8
        mr.inputs["To Max"].default_value = min(1.0, rough * 1.25)
        nt.links.new(tex.outputs["Fac"], mr.inputs["Value"])
        nt.links.new(mr.outputs["Result"], b.inputs["Roughness"])
    return mat


def mottled(name, c1, c2, rough, scale=30.0, specular=0.4):
    """A diffuse surface with low-frequency colour variation (bench tops, housings)."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    b = nt.nodes["Principled BSDF"]
    b.inputs["Roughness"].default_value = rough
    b.inputs["Specular"].default_value = specular
    tex = nt.nodes.new("ShaderNodeTexNoise")
    tex.inputs["Scale"].default_value = scale
    tex.inputs["Detail"].default_value = 6.0
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = (*c1, 1)
    ramp.color_ramp.elements[1].color = (*c2, 1)
    ramp.color_ramp.elements[0].position = 0.3
    ramp.color_ramp.elements[1].position = 0.7
    nt.links.new(tex.outputs["Fac"], ramp.inputs["Fac"])
    nt.links.new(ramp.outputs["Color"], b.inputs["Base Color"])
    fine = nt.nodes.new("ShaderNodeTexNoise")
    fine.inputs["Scale"].default_value = 900.0
    bn = nt.nodes.new("ShaderNodeBump")
    bn.inputs["Strength"].default_value = 0.08
    bn.inputs["Distance"].default_value = 0.0002
    nt.links.new(fine.outputs["Fac"], bn.inputs["Height"])
    nt.links.new(bn.outputs["Normal"], b.inputs["Normal"])
    return mat


def jitter(rng, rgb, k=0.08):
    return tuple(max(0.0, min(1.0, c * (1 + rng.uniform(-k, k)))) for c in rgb)


# ---------------------------------------------------------------------------------------
# Scene parts. Rotor-local frame: bucket 0 on local +X, bucket 1 on local -X, pins along Y.


def build_housing(rng, rec):
    shape = rng.choice(["round", "square"])
    well_r = rng.uniform(60.0, 66.0)
    top_z = rng.uniform(14.0, 24.0)
    floor_z = -52.0
    base_z = -70.0
    c = rng.choice(
        [("white", (0.72, 0.72, 0.70)), ("light grey", (0.45, 0.46, 0.47)),
         ("dark grey", (0.07, 0.075, 0.08)), ("blue grey", (0.16, 0.21, 0.27))]
    )
    mat = mottled("housing", jitter(rng, c[1], 0.03), jitter(rng, c[1], 0.06), rng.uniform(0.3, 0.55), 12.0)
    if shape == "round":
        outer = circle(rng.uniform(84.0, 95.0), 128)
    else:
        h = rng.uniform(84.0, 95.0)
        outer = rounded_rect(h, h, rng.uniform(10.0, 22.0))
    body = new_object("housing", prism_bm(outer, base_z, top_z), mat)
    cutter = new_object("wellcut", lathe_bm([(0, floor_z), (well_r, floor_z), (well_r, top_z - 2.0),
                                              (well_r + 2.5, top_z + 0.01), (well_r + 2.5, top_z + 5), (0, top_z + 5)], 128), None)
    cut(body, cutter)
    add_modifier_bevel(body, 1.2, 3, 30)
    # The bowl: a dark liner of the well, and the drive shaft.
    bowl_c = rng.choice([(0.03, 0.03, 0.035), (0.12, 0.12, 0.125), (0.35, 0.35, 0.36)])
    bowl = principled("bowl", bowl_c, rng.uniform(0.35, 0.6), metallic=0.0, bump=0.2, bump_scale=150)
    liner = lathe_bm([(0, floor_z + 0.3), (well_r - 0.3, floor_z + 0.3), (well_r - 0.3, top_z - 2.5),
                      (well_r - 1.5, top_z - 2.5), (well_r - 1.5, floor_z + 1.5), (0, floor_z + 1.5)], 128)
    new_object("bowl", liner, bowl)
    steel = principled("shaft", (0.6, 0.6, 0.62), 0.3, metallic=1.0)
    new_object("shaft", lathe_bm([(0, floor_z), (4.0, floor_z), (4.0, -6.0), (0, -6.0)], 32), steel)
    rec.update(housing_shape=shape, housing_color=c[0], well_radius_mm=round(well_r, 3),
               housing_top_mm=round(top_z, 3), bowl_grey=bowl_c[0])
    return top_z


def build_bench(rng, rec):
    kind = rng.choice(["white epoxy", "grey laminate", "black phenolic", "light wood"])
    if kind == "light wood":
        mat = bpy.data.materials.new("bench")
        mat.use_nodes = True
        nt = mat.node_tree
        b = nt.nodes["Principled BSDF"]
        b.inputs["Roughness"].default_value = 0.45
        wave = nt.nodes.new("ShaderNodeTexWave")
        wave.inputs["Scale"].default_value = 6.0
        wave.inputs["Distortion"].default_value = 6.0
        wave.inputs["Detail"].default_value = 3.0
        ramp = nt.nodes.new("ShaderNodeValToRGB")
        ramp.color_ramp.elements[0].color = (0.42, 0.25, 0.12, 1)
        ramp.color_ramp.elements[1].color = (0.62, 0.42, 0.24, 1)
        nt.links.new(wave.outputs["Fac"], ramp.inputs["Fac"])
        nt.links.new(ramp.outputs["Color"], b.inputs["Base Color"])
    else:
        base = {"white epoxy": (0.70, 0.70, 0.68), "grey laminate": (0.30, 0.31, 0.31),
                "black phenolic": (0.025, 0.025, 0.027)}[kind]
        mat = mottled("bench", base, jitter(rng, base, 0.12), rng.uniform(0.25, 0.6), 8.0)
    new_object("bench", box_bm(0, 0, -80.0, 900, 900, -70.0), mat)
    rec["bench"] = kind


def build_rotor(rng, rec, metal, half):
    """The rotor arm structure; `half` is the bucket's outer half-size (mm)."""
    kind = rng.choice(["disc", "bar", "spokes"])
    top = 1.0
    bot = -3.5
    parts = []
    slot = half + 1.6  # clearance around a hanging bucket
    if kind == "disc":
        rd = rng.uniform(54.0, 57.0)
        disc = new_object("rotor", prism_bm(circle(rd, 128), bot, top), metal)
        for sx in (1, -1):
            cutter = new_object("slot", box_bm(sx * BUCKET_R, 0, bot - 5, 2 * slot, 2 * slot, top + 5), None)
            cut(disc, cutter)
        lightening = rng.random() < 0.4  # holes that lighten the disc, off the bucket circle
        rec["lightening_holes"] = lightening
        if lightening:
            lr = rng.uniform(4.5, 7.0)
            for sy in (1, -1):
                cutter = new_object("light", prism_bm(circle(lr, 48, 0, sy * 30.0), bot - 5, top + 5), None)
                cut(disc, cutter)
        add_modifier_bevel(disc, 0.6, 2)
        parts.append(disc)
    else:
        arm_w = rng.uniform(3.5, 5.0)
        if kind == "bar":
            w = rng.uniform(16.0, 22.0)
            parts.append(new_object("bar", box_bm(0, 0, bot, 2 * (BUCKET_R - slot) + 0.5, w, top), metal))
        else:
            parts.append(new_object("hubdisc", prism_bm(circle(15.0, 64), bot, top), metal))
            sw = rng.uniform(6.0, 9.0)
            parts.append(new_object("spoke", box_bm(0, 0, bot + 0.5, 2 * (BUCKET_R - slot) + 0.5, sw, top - 0.2), metal))
            ln = rng.uniform(30.0, 44.0)
            parts.append(new_object("spoke2", box_bm(0, 0, bot + 0.5, sw * 0.8, 2 * ln, top - 0.2), metal))
            for sy in (1, -1):
                parts.append(new_object("spoke_end", prism_bm(circle(sw * 0.6, 32, 0, sy * ln), bot + 0.5, top - 0.2), metal))
        for sx in (1, -1):
            # Yoke: two arms beside the bucket and a cross piece beyond it.
            for sy in (1, -1):
                parts.append(new_object("arm", box_bm(sx * BUCKET_R, sy * (slot + arm_w / 2), bot, 2 * slot + 2 * arm_w, arm_w, top - 0.3), metal))
            parts.append(new_object("cross", box_bm(sx * (BUCKET_R + slot + arm_w / 2), 0, bot, arm_w, 2 * slot + 2 * arm_w, top - 0.3), metal))
        for p in parts:
            add_modifier_bevel(p, 0.5, 2)
    rec["rotor"] = kind
    return parts, top


def build_hub(rng, rec, metal, rotor_top):
    kind = rng.choice(["nut", "screws"])
    dark = principled("blacksteel", (0.04, 0.04, 0.045), 0.35, metallic=1.0)
    steel = principled("steel", (0.62, 0.62, 0.64), rng.uniform(0.18, 0.35), metallic=1.0, bump=0.1)
    parts = []
    z = rotor_top
    if kind == "nut":
        s = rng.uniform(4.5, 6.0)  # across-flats half
        ro = s / math.cos(math.radians(30))
        nut_m = rng.choice([steel, dark])
        parts.append(new_object("washer", lathe_bm([(0, z), (ro + 2.5, z), (ro + 2.5, z + 1.2), (0, z + 1.2)], 64), steel, smooth=30))
        hexo = [(ro * math.cos(math.radians(60 * k + 30)), ro * math.sin(math.radians(60 * k + 30))) for k in range(6)]
        nut = new_object("nut", prism_bm(hexo, z + 1.2, z + 1.2 + s * 0.9), nut_m)
        add_modifier_bevel(nut, 0.4, 2)
        parts.append(nut)
        parts.append(new_object("shaft_end", lathe_bm([(0, z), (2.8, z), (2.8, z + 1.2 + s * 0.9 + 1.5), (2.3, z + 1.2 + s * 0.9 + 2.0), (0, z + 1.2 + s * 0.9 + 2.0)], 32), steel, smooth=40))
    else:
        n = rng.choice([3, 4])
        hr = rng.uniform(10.0, 13.0)
        cap = new_object("hubcap", lathe_bm([(0, z), (hr, z), (hr, z + 2.2), (hr - 0.8, z + 3.0), (0, z + 3.0)], 64), metal, smooth=30)
        parts.append(cap)
        a0 = rng.uniform(0, 360)
        for k in range(n):
            a = math.radians(a0 + 360.0 * k / n)
            px, py = 0.62 * hr * math.cos(a), 0.62 * hr * math.sin(a)
            head = new_object("screw", lathe_bm([(0, z + 3.0), (2.2, z + 3.0), (2.2, z + 4.6), (1.9, z + 5.0), (0, z + 5.0)], 32, (px, py, 0)), dark, smooth=40)
            sock = [(px + 1.0 * math.cos(math.radians(60 * j)), py + 1.0 * math.sin(math.radians(60 * j))) for j in range(6)]
            cutter = new_object("sock", prism_bm(sock, z + 3.6, z + 6.0), None)
            cut(head, cutter)
            parts.append(head)
        parts.append(new_object("centre", lathe_bm([(0, z + 3.0), (3.0, z + 3.0), (3.0, z + 3.6), (0, z + 3.6)], 32), dark, smooth=40))
    rec["hub"] = kind
    return parts


def build_bucket(rng, shape, metal, cx, depth, inner):
    """A bucket hanging with its opening on z = 0, centred at local (cx, 0); the hole of
    radius HOLE_R is a real bore `depth` mm deep with a conical seat."""
    parts = []
    ri = HOLE_R
    bore = [(0, -depth - 4.0), (2.0, -depth - 3.6), (ri - 0.2, -depth), (ri, -depth + 0.5), (ri, -0.5),
            (ri + 0.5, 0.0)]
    if shape == "round":
        ro = 8.3
        prof = bore[::-1]
        prof = [(0, -depth - 6.5), (ro - 1.5, -depth - 6.5), (ro, -depth - 4.0), (ro, -0.6), (ro - 0.6, 0.0)] + prof
        # lathe_bm wants axis-to-axis: outer bottom up, over the rim, down the bore to its apex.
        ob = new_object("bucket", lathe_bm(prof, 72, (cx, 0, 0)), metal, smooth=35)
        paint_bore(ob, cx, ri, inner)
        parts.append(ob)
    elif shape == "square":
        hx = 8.2
        ob = new_object("bucket", prism_bm(rounded_rect(hx, hx, 1.8, 4), -depth - 6.0, 0.0), metal)
        ob.data.transform(Matrix.Translation((cx * MM, 0, 0)))
        cutter_prof = [(0, -depth - 4.0), (2.0, -depth - 3.6), (ri - 0.2, -depth), (ri, -depth + 0.5), (ri, 5.0), (0, 5.0)]
        cutter = new_object("bore", lathe_bm(cutter_prof, 72, (cx, 0, 0)), None)
        cut(ob, cutter)
        paint_bore(ob, cx, ri, inner)
        add_modifier_bevel(ob, 0.45, 2, 50)
        parts.append(ob)
    else:  # open frame: a collar with a short bore, posts, and a cup with the seat
        ro = 8.0
        collar = [(ri, -6.0), (ro, -6.0), (ro, -0.5), (ro - 0.5, 0.0), (ri + 0.5, 0.0), (ri, -0.5)]
        parts.append(new_object("collar", lathe_bm(collar, 72, (cx, 0, 0)), metal, smooth=35))
        cup = [(0, -depth - 6.0), (ro - 1.0, -depth - 6.0), (ro, -depth - 4.5), (ro, -depth + 4.0),
               (ri, -depth + 4.0), (ri, -depth + 0.5), (ri - 0.2, -depth), (2.0, -depth - 3.6), (0, -depth - 4.0)]
        cupo = new_object("cup", lathe_bm(cup, 72, (cx, 0, 0)), metal, smooth=35)
        paint_bore(cupo, cx, ri, inner)
        parts.append(cupo)
        # A thin dark sleeve inside the frame keeps the bore a real recess.
        sleeve_m = principled("sleeve", (0.03, 0.03, 0.03), 0.6)
        sleeve = [(ri, -depth + 4.0), (ri + 0.6, -depth + 4.0), (ri + 0.6, -6.0), (ri, -6.0)]
        parts.append(new_object("sleeve", lathe_bm(sleeve, 72, (cx, 0, 0)), sleeve_m, smooth=35))
        for k in range(4):
            a = math.radians(45 + 90 * k)
            px, py = cx + (ro - 1.2) * math.cos(a), (ro - 1.2) * math.sin(a)
            parts.append(new_object("post", prism_bm(circle(1.1, 16, px, py), -depth - 4.5, -5.9), metal, smooth=40))
    # Trunnion pins along local Y, into the yoke arms.
    steel = principled("pin", (0.6, 0.6, 0.62), 0.25, metallic=1.0)
    for sy in (1, -1):
        pin = lathe_bm([(0, -4.0), (1.4, -4.0), (1.4, 4.0), (0, 4.0)], 24)
        bmesh.ops.rotate(pin, verts=pin.verts, cent=(0, 0, 0), matrix=Matrix.Rotation(math.pi / 2, 3, "X"))
        bmesh.ops.translate(pin, verts=pin.verts, vec=(cx * MM, sy * 10.5 * MM, -2.2 * MM))
        parts.append(new_object("pin", pin, steel, smooth=40))
    return parts


def build_tube(rng, color, cx, depth, rec):
    """A 1.5 mL microtube standing in the bore at local (cx, 0), its lip on the opening."""
    parts = []
    cap_kind = rng.choice(["flip", "screw"])
    clear_pp = principled("pp", (0.95, 0.95, 0.95), rng.uniform(0.08, 0.22), transmission=1.0, ior=1.49, specular=0.5)
    if color == "clear":
        body_m = clear_pp
        cap_m = principled("capclear", (0.93, 0.93, 0.92), rng.uniform(0.12, 0.3), transmission=0.92, ior=1.49)
    else:
        rgb = jitter(rng, CAP_RGB[color], 0.06)
        cap_m = principled("cap_" + color, rgb, rng.uniform(0.35, 0.55), specular=0.35)
        body_m = principled("body_" + color, rgb, 0.2, transmission=0.6, ior=1.49)
    rb = HOLE_R - 0.35  # body outer radius
    wall = 0.55
    bottom = -depth + 0.4
    lip_z = rng.uniform(0.6, 1.0)
    body = [(0, bottom - 3.2), (1.5, bottom - 3.0), (rb - 0.5, bottom + 14.0), (rb, bottom + 16.0), (rb, 0.0),
            (rb + 0.9, 0.0), (rb + 0.9, lip_z), (rb - wall, lip_z), (rb - wall, bottom + 16.0),
            (rb - wall - 0.5, bottom + 14.0), (1.0, bottom - 2.5), (0, bottom - 2.6)]
    parts.append(new_object("tube", lathe_bm(body, 48, (cx, 0, 0)), body_m, smooth=40))
    liquid = None
    if color == "clear" and rng.random() < 0.6:
        level = rng.uniform(bottom + 8.0, -4.0)
        liquid = rng.choice([("water", (0.98, 0.98, 0.98)), ("straw", (0.95, 0.85, 0.55)), ("pale pink", (0.97, 0.80, 0.82))])
        liq_m = principled("liquid", liquid[1], 0.02, transmission=1.0, ior=1.33)
        liq = [(0, bottom - 2.5), (0.95, bottom - 2.4), (rb - wall - 0.55, bottom + 14.0), (rb - wall - 0.05, bottom + 16.0),
               (rb - wall - 0.05, level), (0, level)]
        parts.append(new_object("liquid", lathe_bm(liq, 48, (cx, 0, 0)), liq_m, smooth=40))
    a = rng.uniform(0, 2 * math.pi)  # hinge direction
    if cap_kind == "flip":
        top = lip_z + rng.uniform(2.4, 3.2)
        rc = rb + 0.6
        cap = [(0, top - 0.6), (rc - 1.4, top - 0.6), (rc - 1.2, top), (rc - 0.3, top), (rc, top - 0.4), (rc, lip_z),
               (rb - wall - 0.1, lip_z), (rb - wall - 0.1, lip_z - 3.0), (0, lip_z - 3.0)]
        parts.append(new_object("cap", lathe_bm(cap, 64, (cx, 0, 0)), cap_m, smooth=35))
        # Hinge tab and the strap, and the opening tab opposite.
        ca, sa = math.cos(a), math.sin(a)

        def tab(r0, r1, w, z0, z1):
            pts = [(r0, -w / 2), (r1, -w / 2), (r1, w / 2), (r0, w / 2)]
            pts = [(cx + x * ca - y * sa, x * sa + y * ca) for x, y in pts]
            ob = new_object("tab", prism_bm(pts, z0, z1), cap_m)
            add_modifier_bevel(ob, 0.25, 1)
            return ob

        parts.append(tab(rc - 0.5, rc + 2.2, 3.6, lip_z - 0.2, lip_z + 1.0))
        parts.append(tab(rc + 1.2, rc + 2.4, 3.6, lip_z - 0.2, top - 1.0))
        ca, sa = -ca, -sa
        parts.append(tab(rc - 0.5, rc + 2.6, 4.2, top - 1.2, top - 0.5))
    else:
        top = lip_z + rng.uniform(6.0, 8.0)
        rc = rb + 1.3
        n = 36
        knurl = [((rc if k % 2 == 0 else rc - 0.35) * math.cos(math.pi * k / n + a),
                  (rc if k % 2 == 0 else rc - 0.35) * math.sin(math.pi * k / n + a)) for k in range(2 * n)]
        cap = new_object("cap", prism_bm([(cx + x, y) for x, y in knurl], lip_z, top - 0.6), cap_m)
        parts.append(cap)
        parts.append(new_object("captop", lathe_bm([(0, top - 0.7), (rc - 0.2, top - 0.7), (rc - 0.6, top), (0, top)], 64, (cx, 0, 0)), cap_m, smooth=35))
    rec.append({"color": color, "cap": cap_kind, "cap_top_mm": round(top, 3),
                "liquid": liquid[0] if liquid else None})
    return parts


# ---------------------------------------------------------------------------------------
# Lights, world, camera


def kelvin_node(nt, k):
    bb = nt.nodes.new("ShaderNodeBlackbody")
    bb.inputs["Temperature"].default_value = k
    return bb


def build_lights(rng, rec):
    lights = []
    n = rng.choice([1, 2, 2])
    for i in range(n):
        az = rng.uniform(0, 2 * math.pi)
        rad = rng.uniform(0.08, 0.45) if i == 0 else rng.uniform(0.25, 0.7)
        hgt = rng.uniform(0.45, 0.95)
        size = rng.uniform(0.06, 0.45)
        kelvin = rng.uniform(3200, 6500)
        # Irradiance on the rotor, about target W/m^2 from this light: P ~ E pi d^2 / cos^2.
        d = math.hypot(rad, hgt)
        cosang = hgt / d
        share = 1.0 if i == 0 else rng.uniform(0.25, 0.7)
        target = rng.uniform(3.0, 6.0) * share
        power = target * math.pi * d * d / (cosang * cosang)
        ld = bpy.data.lights.new(f"area{i}", "AREA")
        ld.shape = rng.choice(["RECTANGLE", "DISK"])
        ld.size = size
        ld.size_y = size * rng.uniform(0.3, 1.0)
        ld.energy = power
        ld.use_nodes = True
        nt = ld.node_tree
        em = nt.nodes["Emission"]
        nt.links.new(kelvin_node(nt, kelvin).outputs["Color"], em.inputs["Color"])
        ob = bpy.data.objects.new(f"area{i}", ld)
        bpy.context.scene.collection.objects.link(ob)
        ob.location = (rad * math.cos(az), rad * math.sin(az), hgt)
        direction = Vector((0, 0, 0)) - ob.location
        ob.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
        ob.rotation_euler.rotate_axis("Z", rng.uniform(0, math.pi))
        # Record in gantry terms (blender y = -gantry y).
        gx, gy = AXIS[0] + 1000 * ob.location.x, AXIS[1] - 1000 * ob.location.y
        lights.append({"at_gantry_mm": [round(gx, 1), round(gy, 1), round(1000 * hgt, 1)],
                       "size_mm": round(1000 * size, 1), "watts": round(power, 3), "kelvin": round(kelvin)})
    rec["lights"] = lights
    # Environment: a room, light ceiling to darker floor, a colour temperature of its own.
    world = bpy.data.worlds.new("room")
    bpy.context.scene.world = world
    world.use_nodes = True
    nt = world.node_tree
    bg = nt.nodes["Background"]
    tc = nt.nodes.new("ShaderNodeTexCoord")
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].position = 0.35
    ramp.color_ramp.elements[0].color = (0.08, 0.07, 0.06, 1)
    ramp.color_ramp.elements[1].position = 0.85
    ekelvin = rng.uniform(3500, 7500)
    ramp.color_ramp.elements[1].color = (1, 1, 1, 1)
    mr = nt.nodes.new("ShaderNodeMapRange")
    mr.inputs["From Min"].default_value = -1
    mr.inputs["From Max"].default_value = 1
    mix = nt.nodes.new("ShaderNodeMixRGB")
    mix.blend_type = "MULTIPLY"
    mix.inputs["Fac"].default_value = 1.0
    nt.links.new(tc.outputs["Generated"], sep.inputs["Vector"])
    nt.links.new(sep.outputs["Z"], mr.inputs["Value"])
    nt.links.new(mr.outputs["Result"], ramp.inputs["Fac"])
    nt.links.new(ramp.outputs["Color"], mix.inputs["Color1"])
    nt.links.new(kelvin_node(nt, ekelvin).outputs["Color"], mix.inputs["Color2"])
    nt.links.new(mix.outputs["Color"], bg.inputs["Color"])
    world.cycles.sampling_method = "MANUAL"
    world.cycles.sample_map_resolution = 64  # a smooth room needs no finer importance map
    env = rng.uniform(0.12, 0.45)
    bg.inputs["Strength"].default_value = env
    rec["environment"] = {"strength": round(env, 3), "kelvin": round(ekelvin)}


def build_camera(rng, rec):
    """The bench camera at its capture pose, with a pose error on half the frames."""
    if rng.random() < 0.5:
        off = (rng.uniform(-3, 3), rng.uniform(-3, 3))
        dh = rng.uniform(-5, 5)
    else:
        off, dh = (0.0, 0.0), 0.0
    h = CAPTURE_H + dh
    cd = bpy.data.cameras.new("bench")
    cd.lens = LENS_MM
    cd.sensor_width = SENSOR_MM
    cd.sensor_fit = "HORIZONTAL"
    # Half a pixel so that the optical axis lands on pixel-centre coordinates (640, 360).
    cd.shift_x = -0.5 / WIDTH
    cd.shift_y = 0.5 / WIDTH
    cd.clip_start = 0.01
    cd.clip_end = 5.0
    cam = bpy.data.objects.new("bench", cd)
    bpy.context.scene.collection.objects.link(cam)
    cam.location = (off[0] * MM, -off[1] * MM, h * MM)
    cam.rotation_euler = (0.0, 0.0, 0.0)
    bpy.context.scene.camera = cam
    # The webcam's body and its carriage cast a shadow but are not seen by the camera.
    body_m = principled("camera_body", (0.02, 0.02, 0.02), 0.5)
    bodyo = new_object("camera_body", box_bm(off[0], -off[1] + 8.0, h + 2.0, 72, 32, h + 30.0), body_m)
    bodyo.visible_camera = False
    carriage = new_object("carriage", box_bm(off[0] + 20.0, -off[1] + 35.0, h + 25.0, 60, 60, h + 60.0), body_m)
    carriage.visible_camera = False
    rec["camera_offset_mm"] = [round(off[0], 6), round(off[1], 6)]
    rec["height_error_mm"] = round(dh, 6)
    return cam, off, h


def build_post(rng, scene):
    """The compositor: a cheap denoiser (Debian's Blender has no OpenImageDenoise): despeckle
    the fireflies, then an edge-preserving bilateral blur; then the webcam's vignetting."""
    scene.use_nodes = True
    nt = scene.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    rl = nt.nodes.new("CompositorNodeRLayers")
    desp = nt.nodes.new("CompositorNodeDespeckle")
    desp.threshold = 0.5
    desp.threshold_neighbor = 0.5
    bil = nt.nodes.new("CompositorNodeBilateralblur")
    bil.iterations = 1
    bil.sigma_color = rng.uniform(0.12, 0.2)
    bil.sigma_space = rng.uniform(2.0, 3.0)
    ell = nt.nodes.new("CompositorNodeEllipseMask")
    ell.width = 1.25
    ell.height = 1.7
    blur = nt.nodes.new("CompositorNodeBlur")
    blur.filter_type = "FAST_GAUSS"
    blur.size_x = blur.size_y = 300
    mr = nt.nodes.new("CompositorNodeMapRange")
    vig = rng.uniform(0.15, 0.35)
    mr.inputs["To Min"].default_value = 1.0 - vig
    mr.inputs["To Max"].default_value = 1.0
    mix = nt.nodes.new("CompositorNodeMixRGB")
    mix.blend_type = "MULTIPLY"
    mix.inputs["Fac"].default_value = 1.0
    out = nt.nodes.new("CompositorNodeComposite")
    nt.links.new(rl.outputs["Image"], desp.inputs["Image"])
    nt.links.new(desp.outputs["Image"], bil.inputs["Image"])
    nt.links.new(desp.outputs["Image"], bil.inputs["Determinator"])
    nt.links.new(ell.outputs["Mask"], blur.inputs["Image"])
    nt.links.new(blur.outputs["Image"], mr.inputs["Value"])
    nt.links.new(bil.outputs["Image"], mix.inputs[1])
    nt.links.new(mr.outputs["Value"], mix.inputs[2])
    nt.links.new(mix.outputs["Image"], out.inputs["Image"])
    return {"despeckle": True, "bilateral_sigma_color": round(bil.sigma_color, 3),
            "bilateral_sigma_space": round(bil.sigma_space, 3), "vignetting": round(vig, 3)}


# ---------------------------------------------------------------------------------------
# Truth


def gantry_to_px(x, y, lens, h):
    return (CX + FX * (x - lens[0]) / h, CY + FX * (y - lens[1]) / h)


def blender_px(scene, cam, x, y):
    """Blender's own projection of gantry (x, y) on the opening plane, in pixel-centre
    coordinates (Blender raster minus half a pixel)."""
    p = Vector(((x - AXIS[0]) * MM, -(y - AXIS[1]) * MM, 0.0))
    co = world_to_camera_view(scene, cam, p)
    return (co.x * WIDTH - 0.5, (1.0 - co.y) * HEIGHT - 0.5)


def render_frame(args, k):
    rng = random.Random(f"labrun-cycles-{args.seed}-{k}")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    rec = {"seed": args.seed, "index": k}

    rotor_deg = rng.uniform(0.0, 360.0)
    tubes = [rng.choice(COLORS) if rng.random() < 0.5 else None for _ in range(N_BUCKETS)]

    build_bench(rng, rec)
    build_housing(rng, rec)
    metal_c = rng.choice([("silver", (0.86, 0.86, 0.87)), ("grey", (0.36, 0.37, 0.38)),
                          ("black", (0.035, 0.035, 0.04)), ("champagne", (0.82, 0.75, 0.6))])
    metal = principled("anodised", metal_c[1], rng.uniform(0.22, 0.45), metallic=1.0, bump=0.25, bump_scale=300)
    shape = rng.choice(["round", "square", "open frame"])
    bucket_c = rng.choice([("same", None), ("silver", (0.85, 0.85, 0.86)), ("white plastic", (0.75, 0.75, 0.73)),
                           ("black plastic", (0.03, 0.03, 0.03))])
    if bucket_c[1] is None:
        bmat = metal
    elif "plastic" in bucket_c[0]:
        bmat = principled("bucketplastic", bucket_c[1], rng.uniform(0.3, 0.5), bump=0.15)
    else:
        bmat = principled("bucketmetal", bucket_c[1], rng.uniform(0.25, 0.4), metallic=1.0, bump=0.2)
    rotor = bpy.data.objects.new("rotor_frame", None)
    scene.collection.objects.link(rotor)
    parts, rotor_top = build_rotor(rng, rec, metal, 8.3)
    parts += build_hub(rng, rec, metal, rotor_top)
    depth = rng.uniform(30.0, 36.0)
    inner_c = tuple(0.25 * v for v in (bucket_c[1] or metal_c[1]))
    inner = principled("bore", inner_c, rng.uniform(0.55, 0.8), metallic=0.0 if "plastic" in bucket_c[0] else 0.6)
    rec["bore_albedo"] = round(inner_c[0], 4)
    tube_rec = []
    for i in range(N_BUCKETS):
        cx = BUCKET_R if i == 0 else -BUCKET_R  # bucket i at local angle 180 i degrees
        parts += build_bucket(rng, shape, bmat, cx, depth, inner)
        if tubes[i] is not None:
            parts += build_tube(rng, tubes[i], cx, depth, tube_rec)
        else:
            tube_rec.append(None)
    for p in parts:
        p.parent = rotor
    # Gantry angle a is Blender angle -a.
    rotor.rotation_euler = (0.0, 0.0, -math.radians(YAW_DEG + rotor_deg))
    build_lights(rng, rec)
    cam, off, h = build_camera(rng, rec)

    # Render settings.
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = args.samples
    c.use_adaptive_sampling = True
    c.adaptive_threshold = 0.04
    c.adaptive_min_samples = max(1, min(6, args.samples))
    c.use_denoising = False  # Debian's build has no OpenImageDenoise
    c.max_bounces = 6
    c.diffuse_bounces = 1
    c.glossy_bounces = 2
    c.transmission_bounces = 6
    c.transparent_max_bounces = 2
    c.caustics_reflective = False
    c.caustics_refractive = False
    c.blur_glossy = 1.0
    c.sample_clamp_indirect = 4.0
    c.seed = rng.randrange(1 << 20)
    c.filter_width = rng.uniform(1.5, 2.3)  # the C270's lens is soft
    scene.render.threads_mode = "AUTO" if args.threads == 0 else "FIXED"
    if args.threads:
        scene.render.threads = args.threads
    scene.render.resolution_x = WIDTH
    scene.render.resolution_y = HEIGHT
    scene.render.resolution_percentage = args.preview
    scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
    view = rng.choice(["Filmic", "Standard"])
    scene.view_settings.view_transform = view
    scene.view_settings.look = "Medium High Contrast" if view == "Filmic" else "None"
    exposure = rng.uniform(-0.8, 0.1)
    scene.view_settings.exposure = exposure
    scene.render.image_settings.file_format = "JPEG"
    scene.render.image_settings.quality = 92
    scene.render.image_settings.color_mode = "RGB"
    scene.render.use_compositing = True
    rec["post"] = build_post(rng, scene)
    scene.render.use_sequencer = False
    rec.update(rotor_metal=metal_c[0], bucket_shape=shape, bucket_material=bucket_c[0],
               bucket_depth_mm=round(depth, 3), view_transform=view, exposure=round(exposure, 3),
               filter_width_px=round(c.filter_width, 3), samples=args.samples, cycles_seed=c.seed)

    # Truth, in gantry and pixel terms, and Blender's own projection of the same points.
    lens = (AXIS[0] + off[0], AXIS[1] + off[1])
    rc = gantry_to_px(AXIS[0], AXIS[1], lens, h)
    checks = [(AXIS, rc)]
    buckets = []
    for i in range(N_BUCKETS):
        a = math.radians(YAW_DEG + rotor_deg + 360.0 * i / N_BUCKETS)
        g = (AXIS[0] + BUCKET_R * math.cos(a), AXIS[1] + BUCKET_R * math.sin(a))
        px = gantry_to_px(g[0], g[1], lens, h)
        checks.append((g, px))
        buckets.append({"center_px": [round(px[0], 6), round(px[1], 6)], "radius_px": round(HOLE_R * FX / h, 6),
                        "occupied": tubes[i] is not None, "color": tubes[i]})
    bpy.context.view_layer.update()
    worst = 0.0
    for g, px in checks:
        bp = blender_px(scene, cam, *g)
        err = math.hypot(bp[0] - px[0], bp[1] - px[1])
        worst = max(worst, err)
        if err > TOLERANCE_PX:
            raise SystemExit(f"frame {k}: truth {px} for gantry {g} but Blender projects {bp} ({err:.4f} px)")
    rec["projection_check_px"] = round(worst, 6)
    rec["rotor_deg"] = round(rotor_deg, 6)
    rec["tubes"] = tubes
    rec["tube_parts"] = tube_rec

    stem = os.path.join(args.out, f"frame_{k:04d}")
    scene.render.filepath = stem + ".jpg"
    t0 = time.time()
    render_still()
    secs = time.time() - t0
    rec["render_seconds"] = round(secs, 2)
    truth = {"family": "cycles", "rotor_center_px": [round(rc[0], 6), round(rc[1], 6)],
             "rotor_deg": round(rotor_deg, 6), "buckets": buckets, "scene": rec}
    with open(stem + ".json", "w") as f:
        json.dump(truth, f, indent=2)
        f.write("\n")
    print(f"[render_bench] frame {k}: {secs:.1f} s, rotor {rotor_deg:.1f} deg, tubes {tubes}, "
          f"projection check {worst:.4f} px", flush=True)
    return secs


def render_still():
    """Renders the scene's camera to its output path (one place to hook for profiling)."""
    bpy.ops.render.render(write_still=True)


def main():
    args = parse_args()
    os.makedirs(args.out, exist_ok=True)
    total = 0.0
    for k in range(args.first, args.first + args.n):
        total += render_frame(args, k)
    print(f"[render_bench] {args.n} frames, {total:.1f} s rendering, {total / max(1, args.n):.1f} s per frame", flush=True)


if __name__ == "__main__":
    main()
