"""Headless preview renders with the Voxel Shader's pixel shader, through moderngl (the ``preview`` extra).

Shading, as the Voxel Shader's pixel shader describes it, in linear light: with N the unit normal, L the
light's direction of travel and V the direction from the eye to the point,

    diffuse  = saturate(dot(N, -L)) * colour
    H        = normalize(V + L)
    specular = saturate(dot(N, -H)) ^ shininess * specular colour
    output   = diffuse + specular           (then encoded to sRGB for the PNG)

with back-face culling and the depth test on. Normals are the flat normals of the drawn triangles
(from screen-space derivatives), so meshes without normals (watertight output, any model) shade
the same way; for block faces they are the face normals. The context is moderngl's standalone EGL
context: Mesa's llvmpipe without a GPU, the GPU where there is one, no display either way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .choices import (
    DEFAULT_BACKGROUND,
    DEFAULT_LIGHT_DIR,
    DEFAULT_PREVIEW_SIZE,
    DEFAULT_SHININESS,
    DEFAULT_SPECULAR_COLOR,
    DEFAULT_VIEW,
    View,
)
from .choices import VIEWS as VIEWS_NAMES
from .colors import SRGB_BYTE_TO_LINEAR, finite_vertex_colors, linear_to_srgb, parse_hex_color
from .data import WRAP_CODES, CubeMesh, QuadMesh, SourceMesh
from .errors import MissingDependencyError, OptionError, install_hint
from .options import check_choice


class PreviewUnavailable(MissingDependencyError):
    """No moderngl, or no OpenGL to run it on: the conversion is fine, the picture cannot be made."""

    exit_code = 3


#: view name -> direction from the model's centre to the camera (y is up)
VIEWS = {
    "iso": (1.0, 0.8, 1.3),     # three-quarter view from the front right, above
    "front": (0.0, 0.0, 1.0),
    "side": (1.0, 0.0, 0.0),
    "top": (0.0, 1.0, 0.0),
}


def linear_rgb(hex_color: str) -> tuple[float, float, float]:
    """The linear RGB of an sRGB '#rrggbb' (`OptionError` for another spelling)."""
    r, g, b, _ = (float(c) for c in parse_hex_color(hex_color))
    return r, g, b


@dataclass(frozen=True)
class PreviewOptions:
    """How to render a preview; checked when built (`OptionError` naming the field).

    Attributes
    ----------
    size : (int, int)
        Width and height in pixels (of each half with `compare`), 16 .. 16384 each.
    view : str
        A name from `VIEWS`.
    light_dir : (3,) float
        Direction the light travels (towards the model), any length but 0.
    specular_color : (3,) float
        Linear RGB of the highlights.
    shininess : float
        Blinn exponent (>= 0).
    background : (3,) float
        Linear RGB behind the model.
    """

    size: tuple[int, int] = DEFAULT_PREVIEW_SIZE
    view: View = DEFAULT_VIEW
    light_dir: tuple[float, float, float] = DEFAULT_LIGHT_DIR
    specular_color: tuple[float, float, float] = field(default_factory=lambda: linear_rgb(DEFAULT_SPECULAR_COLOR))
    shininess: float = DEFAULT_SHININESS
    background: tuple[float, float, float] = field(default_factory=lambda: linear_rgb(DEFAULT_BACKGROUND))

    def __post_init__(self) -> None:
        w, h = self.size
        if not (16 <= w <= 16384 and 16 <= h <= 16384):
            raise OptionError(f"{{PreviewOptions.size}} must be between 16x16 and 16384x16384, not {w}x{h}",
                              fields=("PreviewOptions.size",))
        check_choice("PreviewOptions", "view", self.view, VIEWS_NAMES)
        if not (np.isfinite(self.light_dir).all() and np.linalg.norm(self.light_dir) > 0):
            raise OptionError("{PreviewOptions.light_dir} must be three finite numbers, not all zero",
                              fields=("PreviewOptions.light_dir",))
        if not (math.isfinite(self.shininess) and self.shininess >= 0):
            raise OptionError(f"{{PreviewOptions.shininess}} must be a number >= 0, not {self.shininess}",
                              fields=("PreviewOptions.shininess",))


#: the command line's flag for each field, for its messages (`OptionError.with_flag`)
PREVIEW_FLAGS = {"PreviewOptions.size": "--preview-size", "PreviewOptions.view": "--preview-view",
                 "PreviewOptions.light_dir": "--light-dir", "PreviewOptions.shininess": "--shininess"}


@dataclass(frozen=True, eq=False)
class Batch:
    """Triangles to draw with one texture (or none).

    Attributes
    ----------
    positions : (3t, 3) float32
        The corners of t triangles, counter-clockwise from outside.
    colors : (3t, 4) float32
        Linear RGBA per corner (multiplies the texture).
    uv : (3t, 2) float32 or None
    texture : (h, w, 4) uint8 or None
        sRGB RGBA, row 0 at v = 0.
    wrap : (str, str)
    """

    positions: np.ndarray
    colors: np.ndarray
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None
    wrap: tuple[str, str] = ("repeat", "repeat")


def batches_of_blocks(mesh: CubeMesh | QuadMesh) -> list[Batch]:
    """The voxel mesh as one untextured batch (vertex or per-triangle colours)."""
    corners = mesh.indices.reshape(-1)
    per_vertex = mesh.vertex_colors()
    colors = per_vertex[corners] if per_vertex is not None else np.repeat(mesh.triangle_colors(), 3, axis=0)
    linear = np.empty((len(corners), 4), np.float32)
    linear[:, :3] = SRGB_BYTE_TO_LINEAR[colors[:, :3]]
    linear[:, 3] = colors[:, 3] / 255.0
    positions = mesh.world_positions()[corners] if mesh.framed else mesh.positions[corners]
    return [Batch(positions=np.ascontiguousarray(positions, np.float32), colors=linear)]


def batches_of_source(mesh: SourceMesh, texture: bool = True) -> list[Batch]:
    """A loaded model, one batch per material: material colour x vertex colour, x texture where it has one."""
    out = []
    for m, material in enumerate(mesh.materials):
        faces = np.flatnonzero(mesh.face_material == m)
        if len(faces) == 0:
            continue
        corners = mesh.faces[faces].reshape(-1)
        colors = np.tile(np.asarray(material.base_color, np.float32), (len(corners), 1))
        if texture and mesh.vertex_colors is not None:
            colors *= finite_vertex_colors(mesh.vertex_colors[corners]).astype(np.float32)
        uv = mesh.uv if texture and material.texture is not None else None
        textured = uv is not None
        out.append(Batch(positions=np.ascontiguousarray(mesh.vertices[corners], np.float32), colors=colors,
                         uv=None if uv is None else np.ascontiguousarray(uv[corners], np.float32),
                         texture=material.texture if textured else None, wrap=material.wrap))
    return out


_VERTEX_SHADER = """
#version 330
uniform mat4 mvp;
in vec3 in_position;
in vec4 in_color;
in vec2 in_uv;
out vec3 world;
out vec4 color;
out vec2 uv;
void main() {
    world = in_position;
    color = in_color;
    uv = in_uv;
    gl_Position = mvp * vec4(in_position, 1.0);
}
"""

_FRAGMENT_SHADER = """
#version 330
uniform vec3 eye;
uniform vec3 light_dir;      // unit, the direction the light travels
uniform vec3 specular_color;
uniform float shininess;
uniform bool textured;
uniform ivec2 wrap;          // 0 repeat, 1 clamp, 2 mirror
uniform sampler2D tex;       // sRGB texture: sampling returns linear light
in vec3 world;
in vec4 color;
in vec2 uv;
out vec4 frag;

float wrap_coord(float t, int mode) {
    if (mode == 1) return clamp(t, 0.0, 1.0);
    if (mode == 2) { float m = mod(t, 2.0); return m > 1.0 ? 2.0 - m : m; }
    return fract(t);
}

void main() {
    vec3 n = normalize(cross(dFdx(world), dFdy(world)));   // the flat normal, towards the eye
    vec4 base = color;
    if (textured) base *= texture(tex, vec2(wrap_coord(uv.x, wrap.x), wrap_coord(uv.y, wrap.y)));
    vec3 diffuse = clamp(dot(n, -light_dir), 0.0, 1.0) * base.rgb;
    vec3 h = normalize(normalize(world - eye) + light_dir);
    vec3 specular = pow(clamp(dot(n, -h), 0.0, 1.0), shininess) * specular_color;
    frag = vec4(diffuse + specular, 1.0);
}
"""

_GL_SRGB8_ALPHA8 = 0x8C43


def camera(bounds_min: np.ndarray, bounds_max: np.ndarray, view: str, aspect: float):
    """Eye position (3,) and model-view-projection matrix (4, 4), framing the bounding sphere.

    Perspective with a 30-degree vertical field of view; the camera stands on the view's direction
    from the centre, far enough that the bounding sphere fits in both directions with 8% to spare.
    """
    centre = (bounds_min + bounds_max) / 2
    radius = max(float(np.linalg.norm(bounds_max - bounds_min)) / 2, 1e-9)
    fov_y = math.radians(30)
    fov_x = 2 * math.atan(math.tan(fov_y / 2) * aspect)
    distance = 1.08 * radius / math.sin(min(fov_x, fov_y) / 2)
    forward = -np.asarray(VIEWS[view], np.float64)
    forward /= np.linalg.norm(forward)
    eye = centre - forward * distance
    up = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.99 else np.array([0.0, 0.0, -1.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    view_m = np.eye(4)
    view_m[0, :3], view_m[1, :3], view_m[2, :3] = right, true_up, -forward
    view_m[:3, 3] = -view_m[:3, :3] @ eye
    near, far = max(distance - radius * 1.5, distance * 1e-3), distance + radius * 1.5
    f = 1 / math.tan(fov_y / 2)
    proj = np.zeros((4, 4))
    proj[0, 0], proj[1, 1] = f / aspect, f
    proj[2, 2], proj[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    proj[3, 2] = -1
    return eye, proj @ view_m


def _context():
    try:
        import moderngl
    except ImportError:
        raise PreviewUnavailable(f"--preview needs moderngl: {install_hint('preview')}") from None
    try:
        return moderngl, moderngl.create_standalone_context(backend="egl")
    except Exception as err:  # moderngl raises plain Exceptions when libEGL or a driver is missing
        raise PreviewUnavailable(f"no OpenGL for the preview ({str(err)[:120]}); install Mesa's EGL "
                                 "(Debian: apt-get install libegl1 libgl1-mesa-dri)") from None


def render(batches: list[Batch], options: PreviewOptions, bounds: tuple[np.ndarray, np.ndarray] | None = None
           ) -> np.ndarray:
    """Render batches to an sRGB image (h, w, 3) uint8, row 0 at the top.

    `bounds` (min (3,), max (3,)) fixes the framing (to show two models with the same camera);
    by default the batches' own bounds.
    """
    moderngl, ctx = _context()
    try:
        return _render(moderngl, ctx, batches, options, bounds)
    finally:
        ctx.release()


def _render(moderngl, ctx, batches, options, bounds) -> np.ndarray:
    w, h = options.size
    if bounds is None:
        points = np.concatenate([b.positions for b in batches]) if batches else np.zeros((1, 3), np.float32)
        bounds = (points.min(axis=0).astype(np.float64), points.max(axis=0).astype(np.float64))
    eye, mvp = camera(bounds[0], bounds[1], options.view, w / h)
    program = ctx.program(vertex_shader=_VERTEX_SHADER, fragment_shader=_FRAGMENT_SHADER)
    program["mvp"].write(mvp.T.astype("f4").tobytes())  # column-major
    program["eye"].value = tuple(float(x) for x in eye)
    light = np.asarray(options.light_dir, np.float64)
    program["light_dir"].value = tuple(float(x) for x in light / np.linalg.norm(light))
    program["specular_color"].value = tuple(float(x) for x in options.specular_color)
    program["shininess"].value = float(options.shininess)
    samples = 4 if ctx.max_samples >= 4 else 0
    color = ctx.renderbuffer((w, h), 4, samples=samples, dtype="f4")  # float: no 8-bit steps in linear light
    depth = ctx.depth_renderbuffer((w, h), samples=samples)
    target = ctx.framebuffer(color_attachments=[color], depth_attachment=depth)
    target.use()
    ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
    ctx.cull_face = "back"
    ctx.front_face = "ccw"
    target.clear(*[float(c) for c in options.background], 1.0)
    for batch in batches:
        if len(batch.positions) == 0:
            continue
        uv = batch.uv if batch.uv is not None else np.zeros((len(batch.positions), 2), np.float32)
        data = np.hstack([batch.positions, batch.colors.astype(np.float32), uv.astype(np.float32)])
        vbo = ctx.buffer(np.ascontiguousarray(data, dtype="f4").tobytes())
        vao = ctx.vertex_array(program, [(vbo, "3f 4f 2f", "in_position", "in_color", "in_uv")])
        texture = None
        program["textured"].value = batch.texture is not None
        if batch.texture is not None:
            tex = np.ascontiguousarray(batch.texture, np.uint8)
            texture = ctx.texture((tex.shape[1], tex.shape[0]), 4, tex.tobytes(), internal_format=_GL_SRGB8_ALPHA8)
            texture.repeat_x = texture.repeat_y = False  # wrapping is done in the shader (mirror too)
            texture.use(0)
            program["tex"].value = 0
            program["wrap"].value = tuple(WRAP_CODES.get(mode, 0) for mode in batch.wrap)
        vao.render(moderngl.TRIANGLES)
        vao.release()
        vbo.release()
        if texture is not None:
            texture.release()
    plain = ctx.renderbuffer((w, h), 4, dtype="f4")
    resolved = ctx.framebuffer(color_attachments=[plain])
    ctx.copy_framebuffer(resolved, target)
    linear = np.frombuffer(resolved.read(components=3, dtype="f4"), np.float32).reshape(h, w, 3)
    for obj in (resolved, plain, target, color, depth, program):
        obj.release()
    return encode_srgb(linear[::-1])  # OpenGL's rows start at the bottom


def encode_srgb(linear: np.ndarray) -> np.ndarray:
    """Linear values (any shape) clipped to [0, 1] and encoded as sRGB bytes (`colors.linear_to_srgb`)."""
    return np.rint(linear_to_srgb(linear) * 255.0).astype(np.uint8)


def png_bytes(image: np.ndarray) -> bytes:
    """(h, w, 3) uint8 as PNG file bytes (no time stamps: the same image gives the same bytes)."""
    import io

    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(image, "RGB").save(out, format="PNG", optimize=False)
    return out.getvalue()


def preview_image(voxels: CubeMesh | QuadMesh, options: PreviewOptions, source: SourceMesh | None = None) -> np.ndarray:
    """The voxel mesh rendered; with `source`, the source model on the left and the voxels on the right,
    with the same camera (framing both) and light."""
    blocks = batches_of_blocks(voxels)
    if source is None:
        return render(blocks, options)
    original = batches_of_source(source)
    points = np.concatenate([b.positions for b in blocks + original])
    bounds = (points.min(axis=0).astype(np.float64), points.max(axis=0).astype(np.float64))
    return np.hstack([render(original, options, bounds), render(blocks, options, bounds)])
