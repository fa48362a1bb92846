"""Set dressing for the studio: textured floors and backdrop walls per scene, varied
lights, and a Cycles quality preset.

Flat single-colour floors make every frame of a scene look alike and give a detector
nothing to tell the ground from a shadow; the textures here are generated procedurally
in numpy from the scene's generator (same seed -> byte-identical PNGs), written into
``tex_dir`` and packed into the .blend, so a saved studio is self-contained.

Geometry is unchanged from the bare studio, on purpose: the floor top stays at z = 0 m
(the people stand on it) and nothing rises above the floor nearer than the 14 m
backdrop walls, so no set object ever stands between a camera (within ~10 m) and the
people. That is also why a boxing ring gets no corner posts or ropes: the visibility
labels (:mod:`synth.visibility`) know only the bodies, and a post hiding a boxer's joint
from one camera would make them wrong.

Every material carries (a) ``diffuse_color`` = the texture's mean colour (linear), which
Workbench shows with ``color_type = 'MATERIAL'``, and (b) a UV-mapped Image Texture node
feeding the Principled BSDF Base Color (and set active), which Cycles and Workbench with
``color_type = 'TEXTURE'`` show.
"""
from __future__ import annotations

import os

import cv2
import numpy as np

import bpy  # this package is the only place that imports bpy
from mathutils import Vector

SCENES = ("boxing", "dance", "crossing")
WALL_DISTANCE_M = 14.0  #: backdrop walls: further from the origin than any camera
WALL_SIZE_M = 28.0
FLOOR_SIZE_M = 40.0  #: the concrete ground around the set
#: Cycles samples per pixel that keep a 640x480 view-frame of the full studio within the
#: 2.5 s budget on a 2-core CPU with OpenImageDenoise (see configure_cycles_quality)
DEFAULT_CYCLES_SAMPLES = 4


# ----------------------------------------------------------------------------------------
# procedural textures: (H, W, 3) float sRGB in [0, 1], tileable unless said otherwise

def _noise(rng, px: int, beta: float = 2.0, stretch_x: float = 1.0, max_px: int = 1024):
    """Zero-mean, unit-std noise (px, px) float32 with power spectrum ~ f^-beta, periodic
    in both axes (made in the Fourier domain, so a REPEAT texture shows no seams).
    ``stretch_x`` > 1 elongates features along x (wood grain), < 1 along y. Above
    ``max_px`` it is made at max_px and upsampled (wrap-padded, so still periodic): a
    2048^2 FFT costs ~9x a 1024^2 one and the lost octave is sub-millimetre detail."""
    n = min(px, max_px)
    fy = np.fft.fftfreq(n)[:, None]
    fx = np.fft.rfftfreq(n)[None, :] * stretch_x
    f = np.sqrt(fx * fx + fy * fy)
    f[0, 0] = 1.0
    amp = f ** (-beta / 2.0)
    amp[0, 0] = 0.0
    z = np.fft.irfft2(np.fft.rfft2(rng.standard_normal((n, n))) * amp, s=(n, n)).astype(np.float32)
    z = (z - z.mean()) / max(float(z.std()), 1e-12)
    if n < px:
        k = px // n
        z = cv2.resize(np.pad(z, 1, mode="wrap"), None, fx=k, fy=k, interpolation=cv2.INTER_LINEAR)
        z = z[k:-k, k:-k]
    return z


def _coords(px: int, tile_m: float):
    """Pixel-centre coordinates (px,) in metres across one tile."""
    return ((np.arange(px, dtype=np.float32) + 0.5) * (tile_m / px))


def _tex_concrete(rng, px: int, tile_m: float):
    """Grey concrete with mottling, fine aggregate and a saw-cut joint at the tile edge."""
    grey = rng.uniform(0.5, 0.62)
    tint = rng.uniform(-0.02, 0.02, size=3).astype(np.float32)
    v = grey * (1 + 0.1 * _noise(rng, px, 2.4) + 0.05 * _noise(rng, px, 0.6))
    img = np.clip(v[..., None] + tint, 0, 1)
    joint = max(2, int(round(0.008 / tile_m * px)))  # 8 mm cut every tile
    img[:joint] *= 0.6
    img[:, :joint] *= 0.6
    return img


def _tex_canvas(rng, px: int, size_m: float):
    """A ring canvas covering the whole ``size_m`` square (one tile): a seeded blue/red/grey
    canvas with weave noise and scuffs, a white border stripe 3.0-3.2 m from the centre
    and a faint centre circle."""
    base = {"blue": (0.18, 0.3, 0.62), "red": (0.66, 0.14, 0.14), "grey": (0.56, 0.57, 0.59)}
    name = ("blue", "red", "grey")[rng.integers(3)]
    rgb = np.clip(np.array(base[name]) + rng.uniform(-0.04, 0.04, size=3), 0, 1).astype(np.float32)
    x = _coords(px, size_m) - size_m / 2  # metres from the centre
    r = np.hypot(x[None, :], x[:, None])
    shade = 1.0 + 0.06 * _noise(rng, px, 2.6) + 0.04 * _noise(rng, px, 0.3)  # stains, weave
    wear = np.exp(-(r / 2.0) ** 2) * np.clip(_noise(rng, px, 2.0), 0, None)
    shade -= rng.uniform(0.04, 0.1) * wear  # footwork scuffs, most near the centre
    img = rgb * shade[..., None]
    ring = np.abs(r - rng.uniform(0.8, 1.1)) < 0.04
    img[ring] = img[ring] * 0.6 + 0.36
    edge = np.maximum(np.abs(x)[None, :], np.abs(x)[:, None])
    stripe = (edge >= 3.0) & (edge <= 3.2)
    img[stripe] = (0.9 + 0.03 * shade[stripe] - 0.03)[:, None] * np.array([1.0, 1.0, 0.98], np.float32)
    return np.clip(img, 0, 1)


def _tex_wood(rng, px: int, tile_m: float):
    """Boards along x (0.125 m wide, staggered butt joints) with grain and per-board tone."""
    woods = ((0.72, 0.52, 0.32), (0.80, 0.64, 0.45), (0.62, 0.42, 0.26), (0.70, 0.46, 0.28))
    rgb = (np.array(woods[rng.integers(len(woods))]) * rng.uniform(0.95, 1.05)).astype(np.float32)
    n_rows = int(round(tile_m / 0.125))
    grain = _noise(rng, px, 2.0, stretch_x=25.0)
    figure = _noise(rng, px, 3.0, stretch_x=4.0)  # slow darker/lighter figure across boards
    fine = _noise(rng, px, 1.0, stretch_x=40.0)
    img = np.empty((px, px, 3), np.float32)
    edges = np.round(np.arange(n_rows + 1) * px / n_rows).astype(int)
    xx = np.arange(px)
    jw = max(1, px // 1500)  # ~2 mm gaps
    for i in range(n_rows):
        y0, y1 = edges[i], edges[i + 1]
        cuts = np.sort(rng.uniform(0, px, size=rng.integers(1, 3)))  # butt joints, wrapping
        board = np.searchsorted(cuts, xx) % len(cuts)  # (px,) which board along the row
        tone = rng.uniform(0.75, 1.15, size=len(cuts)).astype(np.float32)[board]
        phase = rng.uniform(0, 2 * np.pi, size=len(cuts)).astype(np.float32)[board]
        v = (np.arange(y1 - y0, dtype=np.float32) / (y1 - y0))[:, None]  # 0..1 across the board
        rings = 0.5 + 0.5 * np.sin(2 * np.pi * 6 * v + 3.0 * grain[y0:y1] + phase)
        shade = tone * (1.0 - 0.16 * rings ** 3 + 0.04 * fine[y0:y1] + 0.05 * figure[y0:y1])
        band = rgb * shade[..., None]
        gap = np.min(np.abs(((xx[:, None] - cuts[None, :] + px / 2) % px) - px / 2), axis=1) < jw
        band[:, gap] *= 0.45
        band[:jw] *= 0.45
        img[y0:y1] = band
    return np.clip(img, 0, 1)


def _tex_paving(rng, px: int, tile_m: float):
    """Square grey paving slabs in a half bond with dark joints, per-slab tone and speckle."""
    slab_m = (0.4, 0.5)[rng.integers(2)]  # both give an even row count per tile
    n = int(round(tile_m / slab_m))
    s = px / n
    grey = rng.uniform(0.52, 0.66)
    tint = rng.uniform(-0.025, 0.025, size=3).astype(np.float32)
    y = np.arange(px, dtype=np.float32) + 0.5
    row = (y // s).astype(int)  # (px,)
    xs = np.stack([y % px, (y + s / 2) % px])  # (2, px): x within the bond of even/odd rows
    col = (xs // s).astype(int)[row % 2]  # (px, px)
    tone = rng.uniform(0.85, 1.1, size=(n, n))
    tone[rng.random((n, n)) < 0.05] *= rng.uniform(0.75, 0.9)  # a few replaced slabs
    dy = np.minimum(y % s, s - y % s)[:, None]
    dx = np.minimum(xs % s, s - xs % s)[row % 2]
    d_edge = np.minimum(dx, dy)  # pixels to the nearest joint centre line
    joint_px = 0.005 / slab_m * s
    v = grey * tone[row[:, None], col].astype(np.float32)
    v = v * (1 + 0.06 * _noise(rng, px, 2.2) + 0.06 * _noise(rng, px, 0.2))
    v = v * (1 - 0.12 * np.exp(-np.maximum(d_edge - joint_px, 0) / (0.5 * joint_px + 1)))  # worn edges
    img = np.clip(v[..., None] + tint, 0, 1)
    img[d_edge < joint_px] = (np.array([0.22, 0.22, 0.21]) + 0.03 * rng.standard_normal(3)).astype(np.float32)
    return np.clip(img, 0, 1)


def _tex_wall(rng, px: int, kind: str):
    """Backdrop: 'plaster' (painted, mottled; 4 m tile), 'brick' (running bond) or
    'curtain' (vertical folds), both 2 m tiles."""
    if kind == "plaster":
        rgb = rng.uniform([0.45, 0.42, 0.38], [0.85, 0.82, 0.78]).astype(np.float32)
        v = 1 + 0.05 * _noise(rng, px, 2.6) + 0.02 * _noise(rng, px, 0.8)
        return np.clip(rgb * v[..., None], 0, 1)
    y = np.arange(px, dtype=np.float32) + 0.5
    if kind == "brick":  # 26 courses of 77 mm and 9 bricks of 222 mm per 2 m tile
        rgb = rng.uniform([0.5, 0.22, 0.14], [0.66, 0.34, 0.24]).astype(np.float32)
        ch, cw = px / 26, px / 9
        course = (y // ch).astype(int)
        xs = np.stack([y % px, (y + cw / 2) % px])[course % 2]  # (px, px)
        brick = (xs // cw).astype(int)
        tone = rng.uniform(0.8, 1.15, size=(26, 9)).astype(np.float32)[course[:, None], brick]
        img = rgb * (tone * (1 + 0.07 * _noise(rng, px, 1.2)))[..., None]
        mortar = ((y % ch) < ch * 0.13)[:, None] | ((xs % cw) < ch * 0.13)
        img[mortar] = rng.uniform(0.55, 0.7) * np.array([1.0, 0.97, 0.92], np.float32)
        return np.clip(img, 0, 1)
    if kind != "curtain":
        raise ValueError(f"unknown wall kind {kind!r}; choose one of: plaster, brick, curtain")
    rgb = np.array([(0.42, 0.07, 0.09), (0.1, 0.13, 0.36), (0.2, 0.2, 0.22), (0.6, 0.52, 0.42)],
                   np.float32)[rng.integers(4)]
    folds = int(rng.integers(6, 9))  # per 2 m tile: 0.22-0.33 m a fold
    wobble = 0.35 * _noise(rng, px, 4.0)  # folds drift slowly across the wall
    v = 0.72 + 0.28 * np.cos(2 * np.pi * folds * y[None, :] / px + wobble)
    v = v * (1 + 0.03 * _noise(rng, px, 1.0, stretch_x=0.05))  # vertical streaks
    return np.clip(rgb * v[..., None], 0, 1)


# ----------------------------------------------------------------------------------------
# Blender objects

def _srgb_to_linear(c):
    c = np.asarray(c, float)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def textured_material(name: str, img_srgb: np.ndarray, tex_dir: str, roughness: float):
    """Write ``img_srgb`` (H, W, 3) sRGB in [0, 1], row 0 at v = 0, as ``tex_dir/name.png``,
    pack it, and return a material showing it through the object's UVs in Cycles and
    Workbench TEXTURE, and its mean (linear) as the flat colour of Workbench MATERIAL and masks."""
    img8 = np.round(np.clip(img_srgb, 0, 1) * 255).astype(np.uint8)
    path = os.path.join(tex_dir, f"{name}.png")
    if not cv2.imwrite(path, np.ascontiguousarray(img8[::-1, :, ::-1])):  # Blender's v runs up
        raise OSError(f"could not write texture {path}; check that tex_dir {tex_dir!r} is writable")
    image = bpy.data.images.load(path)
    image.pack()  # a saved .blend carries its textures
    mean_lin = _srgb_to_linear(img8.reshape(-1, 3) / 255.0).mean(0)
    m = bpy.data.materials.new(name)
    m.diffuse_color = (*mean_lin, 1.0)
    m.roughness = roughness
    if m.node_tree is None:  # Blender < 5 creates material node trees on request
        m.use_nodes = True
    nt = m.node_tree
    bsdf = nt.nodes.get("Principled BSDF")
    uv = nt.nodes.new("ShaderNodeTexCoord")
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image, tex.extension, tex.interpolation = image, "REPEAT", "Linear"
    nt.links.new(uv.outputs["UV"], tex.inputs["Vector"])
    nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = roughness
    nt.nodes.active = tex  # the node Workbench's TEXTURE colour type shows
    return m


def _plane(name: str, size_m: float, loc, rot, tile_m: float, material, collection):
    """A square plane with a UV map repeating the texture every ``tile_m`` metres."""
    me = bpy.data.meshes.new(name)
    h = size_m / 2
    corners = [(-h, -h), (h, -h), (h, h), (-h, h)]
    me.from_pydata([(x, y, 0.0) for x, y in corners], [], [(0, 1, 2, 3)])
    uv = me.uv_layers.new(name="UVMap")
    for loop in me.loops:  # from_pydata makes no UVs; u, v in tiles from the (-h, -h) corner
        x, y = corners[loop.vertex_index]
        uv.data[loop.index].uv = ((x + h) / tile_m, (y + h) / tile_m)
    me.materials.append(material)
    ob = bpy.data.objects.new(name, me)
    ob.location, ob.rotation_euler = loc, rot
    collection.objects.link(ob)
    return ob


def build_set(scene_name: str, rng: np.random.Generator, collection, tex_dir: str) -> list:
    """Floor, scene set and backdrop walls for ``scene_name``, linked into ``collection``.

    boxing: a 6.4 m ring canvas (white stripe 3.0-3.2 m from the centre); dance: a 7 m
    wooden dance floor; crossing: a 10 m strip of paving slabs. Around it a 40 m concrete
    ground (2 mm lower, so it never shows through the set), and four walls (plaster,
    brick or curtains) at 14 m. The set's top is at z = 0 m. Textures (PNG) go into
    ``tex_dir`` and are packed; every draw comes from ``rng``. Returns the objects.
    """
    if scene_name not in SCENES:
        raise ValueError(f"unknown scene {scene_name!r}; choose one of: {', '.join(SCENES)}")
    os.makedirs(tex_dir, exist_ok=True)
    objs = []
    mat = textured_material("ground", _tex_concrete(rng, 1024, 4.0), tex_dir, 0.9)
    objs.append(_plane("floor", FLOOR_SIZE_M, (0, 0, -0.002), (0, 0, 0), 4.0, mat, collection))
    if scene_name == "boxing":
        size, tile, img, rough = 6.4, 6.4, _tex_canvas(rng, 2048, 6.4), 0.85
    elif scene_name == "dance":
        size, tile, img, rough = 7.0, 3.5, _tex_wood(rng, 2048, 3.5), 0.35
    else:
        size, tile, img, rough = 10.0, 4.0, _tex_paving(rng, 2048, 4.0), 0.9
    name = {"boxing": "ring_canvas", "dance": "dance_floor", "crossing": "pavement"}[scene_name]
    mat = textured_material(name, img, tex_dir, rough)
    objs.append(_plane(name, size, (0, 0, 0.0), (0, 0, 0), tile, mat, collection))
    kinds = {"boxing": ("curtain", "plaster"), "dance": ("curtain", "plaster", "brick"),
             "crossing": ("brick", "plaster")}[scene_name]
    kind = kinds[rng.integers(len(kinds))]
    tile = 4.0 if kind == "plaster" else 2.0
    mat = textured_material(f"wall_{kind}", _tex_wall(rng, 1024, kind), tex_dir, 0.9)
    for i in range(4):  # at 14 m: further than any camera, never between camera and people
        a = i * np.pi / 2
        loc = (WALL_DISTANCE_M * np.cos(a), WALL_DISTANCE_M * np.sin(a), 6.0)  # z -8..20 m
        objs.append(_plane(f"wall_{i}", WALL_SIZE_M, loc, (np.pi / 2, 0.0, a + np.pi / 2), tile, mat,
                           collection))
    return objs


def add_lights(collection, rng: np.random.Generator, scene_name: str) -> list:
    """A sun (elevation 35-70 deg, any azimuth) and 2-3 area lights around the set at
    seeded azimuths, energies, sizes and colour temperatures, plus a seeded world
    background (``world.color`` and the Background node). crossing is outdoors (a
    stronger, whiter sun and a bluish sky), boxing and dance indoors. Only Cycles shows
    these; Workbench lights with its studio light. The world is ``bpy.context.scene``'s
    (made if missing). Returns the light objects."""
    if scene_name not in SCENES:
        raise ValueError(f"unknown scene {scene_name!r}; choose one of: {', '.join(SCENES)}")
    outdoor = scene_name == "crossing"
    objs = []
    sun = bpy.data.lights.new("sun", "SUN")
    sun.energy = rng.uniform(3.0, 5.0) if outdoor else rng.uniform(1.0, 2.5)
    sun.use_temperature = True
    sun.temperature = rng.uniform(5200, 6500) if outdoor else rng.uniform(4200, 5800)
    sun.angle = np.radians(rng.uniform(0.5, 3.0))  # soft shadow edge
    ob = bpy.data.objects.new("sun", sun)
    elevation_deg = rng.uniform(35.0, 70.0)
    ob.rotation_euler = (np.radians(90.0 - elevation_deg), 0.0, rng.uniform(0, 2 * np.pi))
    collection.objects.link(ob)
    objs.append(ob)
    n_area = int(rng.integers(2, 4))
    az0 = rng.uniform(0, 2 * np.pi)
    for i in range(n_area):
        a = bpy.data.lights.new(f"area{i}", "AREA")
        a.energy = rng.uniform(450.0, 750.0) * (0.6 if outdoor else 1.0)
        a.size = rng.uniform(3.0, 5.0)
        a.use_temperature = True
        a.temperature = rng.uniform(4000, 6500)
        o = bpy.data.objects.new(f"area{i}", a)
        ang = az0 + 2 * np.pi * i / n_area + rng.uniform(-0.3, 0.3)
        r_m, z_m = rng.uniform(5.0, 7.0), rng.uniform(4.0, 6.0)
        o.location = (r_m * np.cos(ang), r_m * np.sin(ang), z_m)
        o.rotation_mode = "QUATERNION"  # -Z (the emitting side) toward the set's centre
        o.rotation_quaternion = (Vector((0.0, 0.0, 1.0)) - Vector(o.location)).to_track_quat("-Z", "Y")
        collection.objects.link(o)
        objs.append(o)
    sc = bpy.context.scene
    if sc.world is None:
        sc.world = bpy.data.worlds.new("world")
    if outdoor:
        rgb = rng.uniform([0.35, 0.42, 0.52], [0.5, 0.58, 0.72])
    else:
        rgb = rng.uniform(0.15, 0.35) * rng.uniform(0.9, 1.1, size=3)
    sc.world.color = tuple(rgb)
    if sc.world.node_tree is None:
        sc.world.use_nodes = True
    bg = sc.world.node_tree.nodes.get("Background")
    if bg is not None:
        bg.inputs["Color"].default_value = (*rgb, 1.0)
        bg.inputs["Strength"].default_value = rng.uniform(0.6, 1.2)
    return objs


def configure_cycles_quality(scene, samples: int = DEFAULT_CYCLES_SAMPLES):
    """Cycles on the CPU at ``samples`` spp with OpenImageDenoise (CPU, albedo + normal
    guides), adaptive sampling, few bounces and persistent data (the scene is built
    once, rendered many times).

    The default, 4 spp, is what meets the 2.5 s per view-frame budget: on a 2-core CPU a
    640x480 frame of a full set (dance floor, walls, lights) with two 2 m cubes standing
    in for people took 2.2 / 3.6 / 6.7 s at 4 / 8 / 16 spp (the bare two-cube scene:
    2.1 / 3.5 / 6.2 s at 8 / 16 / 32 spp). About 0.4 s of each frame is fixed and 0.4 s
    is the denoiser; with albedo and normal guides 4 spp already denoises to a clean
    image of matte floors and bodies.
    """
    if int(samples) < 1:
        raise ValueError(f"samples must be >= 1 per pixel, got {samples!r}")
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = int(samples)
    cy.use_adaptive_sampling = True
    cy.adaptive_threshold = 0.05  # noise level the denoiser cleans up anyway
    cy.adaptive_min_samples = min(4, int(samples))
    cy.use_denoising = True
    cy.denoiser = "OPENIMAGEDENOISE"
    cy.denoising_use_gpu = False
    cy.denoising_input_passes = "RGB_ALBEDO_NORMAL"  # albedo keeps the floor texture sharp
    # ACCURATE prefiltering of albedo/normal cost ~5 s a 640x480 frame on 2 cores, for
    # no visible gain on matte floors and bodies
    cy.denoising_prefilter = "FAST"
    cy.use_light_tree = False  # 3-4 lights: the tree's overhead (~20 %) buys nothing
    # matte bodies and floors under soft lights: two diffuse bounces carry nearly all of it
    cy.max_bounces, cy.diffuse_bounces, cy.glossy_bounces = 3, 2, 1
    cy.transmission_bounces = cy.volume_bounces = cy.transparent_max_bounces = 0
    cy.caustics_reflective = cy.caustics_refractive = False
    cy.sample_clamp_indirect = 10.0  # fireflies at few samples
    scene.render.use_persistent_data = True
