"""Mitsuba XML for the scene dicts of the readers: ``timebound convert``.

:func:`convert` reads a scene file with a reader and writes a Mitsuba XML
file that ``mi.load_file`` renders: in-memory meshes become PLY files in
``<name>_meshes/`` next to it, images of image maps EXR files in
``<name>_textures/``. The readers hand Mitsuba loaded BSDFs and emitters (one
object shared by all shapes of a material); the writer needs the dicts they
came from, so it runs the reader with a loader that records them, and writes
each shared one once, referenced by id.

Materials are Mitsuba's own plugins by default (``portable``), so that the
file renders without timebound; ``portable=False`` keeps the ``classic``
BSDF, which needs ``import timebound`` before ``mi.load_file``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import mitsuba as mi
import numpy as np

#: Plugin type -> XML tag of its kind.
CATEGORIES = {
    **dict.fromkeys(("perspective", "orthographic", "thinlens"), "sensor"),
    **dict.fromkeys(("hdrfilm",), "film"),
    **dict.fromkeys(("box", "gaussian", "tent"), "rfilter"),
    **dict.fromkeys(("independent", "stratified"), "sampler"),
    **dict.fromkeys(("point", "spot", "directional", "area", "constant", "envmap",
                     "classic_light"), "emitter"),
    **dict.fromkeys(("sphere", "rectangle", "disk", "cylinder", "cube", "ply", "obj"), "shape"),
    **dict.fromkeys(("diffuse", "conductor", "dielectric", "twosided", "blendbsdf", "null",
                     "classic", "plastic", "roughplastic"), "bsdf"),
    **dict.fromkeys(("bitmap", "checkerboard", "tachyon_wood"), "texture"),
    **dict.fromkeys(("path", "timebound"), "integrator"),
}
_POINTS = ("center", "position", "origin", "target", "up")
_VECTORS = ("direction",)


class Recorder:
    """A loader for the readers (``mi.load_dict`` that remembers, per
    object, the dict it was made from)."""

    def __init__(self):
        self.sources: dict[int, tuple[object, dict]] = {}

    def __call__(self, plugin: dict):
        obj = mi.load_dict(plugin)
        self.sources[id(obj)] = (obj, plugin)
        return obj

    def source(self, obj) -> dict:
        found = self.sources.get(id(obj))
        if found is None or found[0] is not obj:
            raise ValueError(f"cannot write {type(obj).__name__} objects that no reader made")
        return found[1]


class _Writer:
    def __init__(self, out: Path, recorder: Recorder):
        self.out = out
        self.recorder = recorder
        self.meshes = Path(f"{out.stem}_meshes")
        self.textures = Path(f"{out.stem}_textures")
        self.shared: dict[int, str] = {}     # id(object) -> XML id
        self.head: list[str] = []            # shared plugins, written first
        self.files: list[tuple[Path, object]] = []

    # -- values -------------------------------------------------------------
    def value(self, name: str, value, indent: str) -> list[str]:
        n = quoteattr(name)
        if isinstance(value, bool):
            return [f'{indent}<boolean name={n} value="{str(value).lower()}"/>']
        if isinstance(value, (int, np.integer)):
            return [f'{indent}<integer name={n} value="{int(value)}"/>']
        if isinstance(value, (float, np.floating)):
            return [f'{indent}<float name={n} value="{float(value)!r}"/>']
        if isinstance(value, str):
            return [f'{indent}<string name={n} value={quoteattr(value)}/>']
        if isinstance(value, (list, tuple)) and name in _POINTS:
            return [f'{indent}<point name={n} value="{_numbers(value)}"/>']
        if isinstance(value, (list, tuple)) and name in _VECTORS:
            return [f'{indent}<vector name={n} value="{_numbers(value)}"/>']
        if isinstance(value, (mi.ScalarTransform4f, mi.ScalarTransform3f)):
            matrix = np.array(value.matrix, dtype=np.float64).ravel()
            return [f'{indent}<transform name={n}>',
                    f'{indent}    <matrix value="{_numbers(matrix)}"/>', f'{indent}</transform>']
        if isinstance(value, mi.Bitmap):
            path = self.textures / f"{name}_{len(self.files)}.exr"
            self.files.append((path, value))
            return [f'{indent}<string name="filename" value={quoteattr(path.as_posix())}/>']
        if isinstance(value, dict):
            return self.plugin(name, value, indent)
        if isinstance(value, mi.Mesh):
            return self.mesh(name, value, indent)
        if isinstance(value, mi.Object):
            return [self.reference(name, value, indent)]
        raise ValueError(f"{name}: cannot write a {type(value).__name__} to Mitsuba XML")

    def plugin(self, name: str, plugin: dict, indent: str, xml_id: str | None = None) -> list[str]:
        kind = plugin["type"]
        if kind == "rgb":
            return [f'{indent}<rgb name={quoteattr(name)} value="{_numbers(plugin["value"])}"/>']
        category = CATEGORIES.get(kind)
        if category is None:
            raise ValueError(f"{name}: cannot write plugins of type {kind!r} to Mitsuba XML")
        attrs = f' type={quoteattr(kind)}'
        # At the top a plugin has an id; nested, the name of its property.
        attrs += f' id={quoteattr(xml_id)}' if xml_id is not None else f' name={quoteattr(name)}'
        lines = [f"{indent}<{category}{attrs}>"]
        for key, value in plugin.items():
            if key != "type":
                lines += self.value(key, value, indent + "    ")
        return lines + [f"{indent}</{category}>"]

    def reference(self, name: str, obj, indent: str) -> str:
        """A shared BSDF or emitter: written once at the top, referenced."""
        key = id(obj)
        if key not in self.shared:
            xml_id = f"{name}_{len(self.shared)}"
            self.shared[key] = xml_id
            source = dict(self.recorder.source(obj))
            self.head += self.plugin(name, source, "    ", xml_id=xml_id)
        return f'{indent}<ref name={quoteattr(name)} id={quoteattr(self.shared[key])}/>'

    def mesh(self, name: str, mesh: mi.Mesh, indent: str) -> list[str]:
        path = self.meshes / f"{name}.ply"
        self.files.append((path, mesh))
        lines = [f'{indent}<shape type="ply" id={quoteattr(name)}>',
                 f'{indent}    <string name="filename" value={quoteattr(path.as_posix())}/>']
        if not mesh.has_vertex_normals():
            lines.append(f'{indent}    <boolean name="face_normals" value="true"/>')
        lines.append(self.reference("bsdf", mesh.bsdf(), indent + "    "))
        if mesh.emitter() is not None:
            emitter = dict(self.recorder.source(mesh.emitter()))
            lines += self.plugin("emitter", emitter, indent + "    ")
        return lines + [f"{indent}</shape>"]

    # -- the file -------------------------------------------------------------
    def scene(self, scene: dict) -> str:
        body = []
        for key, value in scene.items():
            if key == "type":
                continue
            if isinstance(value, dict):
                body += self.plugin(key, value, "    ", xml_id=key)
            else:
                body += self.value(key, value, "    ")
        return "\n".join(['<scene version="3.0.0">', *self.head, *body, "</scene>", ""])

    def write_files(self, directory: Path) -> None:
        for path, obj in self.files:
            target = directory / path
            target.parent.mkdir(parents=True, exist_ok=True)
            if isinstance(obj, mi.Mesh):
                obj.write_ply(str(target))
            else:
                obj.write(str(target))


def _numbers(values) -> str:
    if isinstance(values, (int, float)):
        values = [values] * 3
    return ", ".join(repr(float(v)) for v in values)


def convert(source: str | os.PathLike, out: str | os.PathLike, *, portable: bool = True,
            **options) -> Path:
    """Write the scene file ``source`` (``.nff``, ``.dat``, ``.ac``) as the
    Mitsuba XML file ``out``, with a ``path`` integrator of the file's ray
    depth. Written beside ``out`` into temporary names and renamed, so that a
    failure leaves no half-written scene. Returns ``out``."""
    from . import to_dict_with_info
    recorder = Recorder()
    reader_options = dict(options, load=recorder)
    if Path(source).suffix.lower() != ".ac":
        reader_options["portable"] = portable
    scene, info = to_dict_with_info(source, **reader_options)
    scene = dict(scene)
    scene.setdefault("integrator", {"type": "path",
                                    "max_depth": int(getattr(info, "max_depth", -1))})
    out = Path(out)
    writer = _Writer(out, recorder)
    text = writer.scene(scene)
    directory = out.parent if str(out.parent) else Path(".")
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=directory, prefix=f".{out.stem}-") as staging:
        staging = Path(staging)
        writer.write_files(staging)
        (staging / out.name).write_text(text)
        for folder in (writer.meshes, writer.textures):
            if (staging / folder).exists():
                final = directory / folder
                if final.exists():
                    shutil.rmtree(final)
                os.replace(staging / folder, final)
        os.replace(staging / out.name, out)
    return out

