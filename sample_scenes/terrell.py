"""Terrell: a checkered cube and gridded spheres passing a camera at rest, and riding along.

The camera sits at the origin looking along +Y (+Z up, +X to the right).  Three objects fly to
the right (+X) past it, 6.5 units away: a cube (side 2) approaching on the left, a sphere
(radius 1) abeam, straight ahead, and an identical sphere receding on the right; a row of small
lamps at rest in the world (6 500 K) hangs above and behind them.  Every emitter is a Blender
Blackbody emission, so every colour change is the Doppler shift of a Planck spectrum, exact: the
cube's faces are each a 3 × 3 checker of 12 000 K and 5 000 K cells (centre and corners hot),
the spheres 10 000 K with a latitude/longitude grid (lines every 30°, 40 % as bright), their
poles turned toward the camera's path (−Y).

Each frame is one panel (the objects' ``starbow.velocity`` and locations are keyed, constant):

1. everything at rest;
2. the cube and spheres at β = 0.5 (γ = 1.155);
3. at β = 0.9 (γ = 2.294);
4. at β = 0.9 with the camera riding along at β = 0.9 (``cam.starbow.velocity`` keyed there).

An object's location at a frame is its state at that frame's time, but the camera sees it where
its light left it.  So each object is placed where its origin's light, reaching the camera now,
left it at the *seen* position (:data:`CUBE_SEEN`, :data:`SPHERE_SEEN`, :data:`RECEDING_SEEN`):
``τ β`` further on (τ the light's path, :func:`placement`), 5.85 units at β = 0.9 for the
sphere.  In frame 4 the objects are at rest in the camera's frame, at the offsets of frame 1
(:func:`riding_placement`).

What to look at (docs/gallery.md, "Terrell"):

* the cube looks *turned*: at rest you see its front and, by perspective, a little of its right
  side; at β = 0.9 its trailing (left, −X) face, which faces away from you, fills half of it, as
  if it had turned by 75°: the light now reaching you left that face backward in the cube's own
  frame, and the cube moved out of its way (the Penrose–Terrell "rotation"); its straight edges
  bend (the image of a moving straight edge is a curve);
* the abeam sphere's outline stays a circle, of the same size, and its grid's pole, which faces
  you at rest, moves toward its leading limb: it looks turned by arcsin β (30°, 64°), though in
  the world it is contracted by 1/γ along its motion;
* colours: the light of the approaching cube is blueshifted at β = 0.5, that of the receding
  sphere redshifted, and that of the sphere abeam (leaving at right angles to the motion) shows
  the transverse redshift: T is seen as T/γ (10 000 K as 8 660 K, 4 360 K); at β = 0.9 even the
  approaching cube is red of its rest colour (blueshift needs light leaving within 51° of the
  motion); the searchlight dims what is redshifted;
* riding along (frame 4), the cube and spheres look exactly as at rest (the two Doppler factors
  cancel, D_obs·D_e = 1, and the shapes are those of frame 1), while the lamps at rest in the
  world rush by: crowded toward the motion, red across from you (D = γ), dark behind.

Build it and render the four panels with::

    .venv/bin/starbow python sample_scenes/terrell.py --output out/terrell.blend
    .venv/bin/starbow render out/terrell.blend --frames 1-4 --method direct \\
        --output out/terrell_####.png
"""

import math
import os
import sys

import bpy
from bpy_extras import anim_utils

if (_HERE := os.path.dirname(os.path.abspath(__file__))) not in sys.path:
    sys.path.insert(0, _HERE)  # for scene_kit, also when imported as a package module (demo)
import penrose_terrell  # noqa: E402  (its grid material)
import scene_kit  # noqa: E402

#: The panels, one per frame: (frame, objects' β along +X, camera's β along +X).
PANELS = ((1, 0.0, 0.0), (2, 0.5, 0.0), (3, 0.9, 0.0), (4, 0.9, 0.9))
CUBE_HALF = 1.0  # half the cube's side
CELLS = 3  # checker cells along each face edge
CUBE_HOT = 12000.0  # the checker: each face's centre and corner cells
CUBE_COOL = 5000.0  # the other cells
SPHERE_RADIUS = 1.0
SPHERE_T = 10000.0  # (Blender's Blackbody colour clamps above 12 000 K)
#: Where the camera sees each object's origin (where its light left it), every frame: the cube
#: approaching on the left, the sphere abeam (straight ahead), a second sphere receding.
CUBE_SEEN = (-3.0, 6.5, -0.45)
SPHERE_SEEN = (0.0, 6.5, 0.0)
RECEDING_SEEN = (3.0, 6.5, -0.45)
LENS = 22.0  # mm on a 36 mm sensor: 79° across
LAMP_T = 6500.0
LAMP_SIZE = 0.3
LAMP_Y = 12.0  # the lamps: above and behind the moving objects
LAMP_Z = 3.0
LAMP_X0 = -60.0  # the lamps at x = −60, −58.5 … 15: frame 4 sees them too
LAMP_STEP = 1.5
LAMP_COUNT = 51
LAMP_XS = tuple(LAMP_X0 + LAMP_STEP * i for i in range(LAMP_COUNT))
CUBE = "Cube"
SPHERE = "Sphere"  # abeam
RECEDING = "Sphere receding"
LAMPS = "Lamps at rest"


def gamma(beta):
    """The Lorentz factor of speed ``beta``."""
    return 1.0 / math.sqrt((1.0 - beta) * (1.0 + beta))


def placement(seen, beta):
    """The location "now" of an object moving with ``beta`` along +X whose origin the camera at
    the origin sees at ``seen``: its light left ``seen`` ``τ = |seen|`` ago, and the object has
    moved ``τ β`` on since (c = 1, lengths in scene units).

    >>> placement((0.0, 6.0, 0.0), 0.8)
    (4.8, 6.0, 0.0)
    """
    tau = math.sqrt(sum(c * c for c in seen))
    return (seen[0] + tau * beta, seen[1], seen[2])


def riding_placement(rest_offset, beta):
    """The location, at the frame's time in the world, of an object at rest beside a camera at
    the origin that moves with it at ``beta`` along +X, at ``rest_offset`` from the camera in
    their common rest frame: the offset along the motion is contracted by 1/γ.

    >>> riding_placement((3.0, 6.0, 0.0), 0.8)
    (1.8, 6.0, 0.0)
    """
    x, y, z = rest_offset
    return (round(x / gamma(beta), 12), y, z)


def _key_constant(ob, data_path, frames_values, size):
    """Key ``ob.<data_path>`` (a vector of ``size``) to each ``(frame, value)``, constant."""
    owner, prop = (ob.starbow, "velocity") if data_path == "starbow.velocity" else (ob, data_path)
    for frame, value in frames_values:
        setattr(owner, prop, value)
        ob.keyframe_insert(data_path, frame=frame)
    ad = ob.animation_data
    bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
    for i in range(size):
        fc = bag.fcurves.find(data_path, index=i)
        for k in fc.keyframe_points:
            k.interpolation = "CONSTANT"
        fc.update()


def cube_faces(half=CUBE_HALF, cells=CELLS):
    """The cube's vertices and quads, each face a ``cells`` × ``cells`` grid, and each quad's
    checker parity (0: hot, the face's centre and corners for odd ``cells``)."""
    verts, index, faces, parity = [], {}, [], []

    def vert(p):
        key = tuple(round(c, 9) for c in p)
        if key not in index:
            index[key] = len(verts)
            verts.append(key)
        return index[key]

    step = 2.0 * half / cells
    for axis in range(3):
        a, b = (axis + 1) % 3, (axis + 2) % 3
        for sign in (-1.0, 1.0):
            for i in range(cells):
                for j in range(cells):
                    quad = []
                    for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        p = [0.0, 0.0, 0.0]
                        p[axis] = sign * half
                        p[a] = -half + (i + di) * step
                        p[b] = -half + (j + dj) * step
                        quad.append(vert(p))
                    if sign < 0:  # outward normals: (a × b) is +axis
                        quad.reverse()
                    faces.append(tuple(quad))
                    parity.append((i + j) % 2)
    return verts, faces, parity


def build_cube(name=CUBE):
    """The checkered cube: one mesh, material slot 0 hot, 1 cool (one temperature per slot)."""
    verts, faces, parity = cube_faces()
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    for mat in (scene_kit.emission_material(f"Cube {CUBE_HOT:.0f}K", CUBE_HOT),
                scene_kit.emission_material(f"Cube {CUBE_COOL:.0f}K", CUBE_COOL)):
        me.materials.append(mat)
    me.polygons.foreach_set("material_index", parity)
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def build_lamps(name=LAMPS):
    """Small 6 500 K cubes in a row at rest in the world (one mesh)."""
    verts, faces = [], []
    h = LAMP_SIZE / 2
    for x in LAMP_XS:
        base = len(verts)
        verts += [(x + sx * h, LAMP_Y + sy * h, LAMP_Z + sz * h)
                  for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
        faces += [tuple(base + i for i in q) for q in
                  ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4),
                   (1, 5, 7, 3))]
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    me.materials.append(scene_kit.emission_material(f"Lamp {LAMP_T:.0f}K", LAMP_T))
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def build_sphere(name, material):
    """A UV sphere with ``material`` (the grid), its grid's pole (+Z) turned toward −Y."""
    bpy.ops.mesh.primitive_uv_sphere_add(radius=SPHERE_RADIUS, segments=64, ring_count=32)
    ob = bpy.context.object
    ob.name = ob.data.name = name
    ob.rotation_euler = (math.pi / 2, 0.0, 0.0)
    ob.data.materials.append(material)
    bpy.ops.object.shade_smooth()
    return ob


def object_states(seen):
    """``{frame: (location, velocity)}`` of an object seen at ``seen`` in each panel."""
    out = {}
    for frame, beta, cam_beta in PANELS:
        if cam_beta:
            if cam_beta != beta:
                raise ValueError("the riding panel needs the camera at the objects' speed")
            loc = riding_placement(seen, beta)
        else:
            loc = placement(seen, beta)
        out[frame] = (loc, (beta, 0.0, 0.0))
    return out


def build(path=None, *, resolution=(640, 360), samples=16, lens=LENS):
    """Build the Terrell scene in a fresh file (frames 1–4: :data:`PANELS`); save it to
    ``path`` when given."""
    scene = scene_kit.fresh_scene("Terrell", resolution=resolution, samples=samples,
                                  view_transform="AgX", world="Black")
    scene.frame_start, scene.frame_end = PANELS[0][0], PANELS[-1][0]
    cube = build_cube()
    mat = penrose_terrell.grid_material(f"Sphere {SPHERE_T:.0f}K grid", SPHERE_T, 1.0)
    spheres = [build_sphere(name, mat) for name in (SPHERE, RECEDING)]
    build_lamps()
    cam = scene_kit.add_camera(lens=lens, sensor_width=36.0, clip=(0.05, 500.0))
    if not hasattr(cam, "starbow"):
        raise RuntimeError("the Starbow add-on is not registered: run this with "
                           "`starbow python` (the scene's motion is its Starbow velocities)")
    cam.starbow.velocity_mode = "WORLD"
    _key_constant(cam, "starbow.velocity",
                  [(f, (cb, 0.0, 0.0)) for f, _, cb in PANELS], 3)
    for ob, seen in zip((cube, *spheres), (CUBE_SEEN, SPHERE_SEEN, RECEDING_SEEN)):
        ob.starbow.velocity_mode = "WORLD"
        states = object_states(seen)
        _key_constant(ob, "location", [(f, s[0]) for f, s in states.items()], 3)
        _key_constant(ob, "starbow.velocity", [(f, s[1]) for f, s in states.items()], 3)
    scene.frame_set(PANELS[-2][0])  # β = 0.9, the camera at rest
    scene_kit.save(path)
    return scene


def main(argv=None):
    p = scene_kit.scene_parser(__doc__, resolution=(640, 360), samples=16)
    p.add_argument("--lens", type=float, default=LENS, help="focal length, mm (36 mm sensor)")
    a = p.parse_args(argv)
    build(a.output, resolution=tuple(a.resolution), samples=a.samples, lens=a.lens)
    print(f"saved {a.output}")


if __name__ == "__main__":
    main(sys.argv[1:])
