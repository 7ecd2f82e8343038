"""Any robot description (URDF or SDF) made Drake-ready once, offline, in a user cache folder.

Drake's SceneGraph takes the convex hull of a collision mesh only from ``.obj``, ``.vtk``
or ``.gltf`` files ("MakeConvexHull only applies to .obj, .vtk, and .gltf meshes"), and
the descriptions shipped by ``example-robot-data`` use ``.stl`` and ``.dae``.
:func:`drake_ready` resolves every mesh of a model file through its package map,
converts each mesh Drake cannot use into a Wavefront OBJ with trimesh (pycollada reads
``.dae``; visual meshes keep their materials, and a file of more than
:data:`VISUAL_TRIANGLE_BUDGET` triangles is decimated to about that many, within 1 %), and writes three copies of the model
into the cache, every mesh pointing at an absolute path:

* ``model.<ext>``: visual and collision geometry (SceneGraph's queries and contact);
* ``model_visual.<ext>``: visual geometry only (drawn; no contact queries per step);
* ``model_ghost.<ext>``: the collision shapes drawn as visuals (light translucent copies
  for the viewer's belief and goal arms; a link without collision shapes keeps its visuals).

Nothing else in the file changes. The folder is
``$XDG_CACHE_HOME/drake-aic/models/<name>-<hash>``, the hash covering the model file's
text, the resolved mesh paths and :data:`_FORMAT`; it is built in a temporary folder
beside it and renamed into place (as :mod:`drake_aic.plants.meshes` does for the Panda),
so concurrent sweep workers never see half a conversion. Nothing is downloaded.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

from drake_aic.plants.meshes import cache_root

__all__ = ["EXAMPLE_ROBOT_DATA", "drake_ready", "example_robot_data_root", "resolve_uri"]

#: The package name under which ``example-robot-data`` registers its models (package://example-robot-data/...).
EXAMPLE_ROBOT_DATA = "example-robot-data"
_RELATIVE = Path("cmeel.prefix/share/example-robot-data")
_DRAKE_MESHES = (".obj", ".vtk", ".gltf")
_FORMAT = "arm6"  # bump when the conversion's output changes
#: A visual mesh file with more triangles than this is decimated to it (quadric decimation,
#: as the Panda's meshes are: drake_aic.plants.meshes), so that a replay page stays small and a
#: browser draws it; collision meshes are never changed (contact, hulls and pose checks).
VISUAL_TRIANGLE_BUDGET = 5_000


def example_robot_data_root() -> Path | None:
    """The folder above ``robots/`` of the installed ``example-robot-data`` (None if absent)."""
    roots = [sysconfig.get_paths().get(k) for k in ("purelib", "platlib")] + list(sys.path)
    for r in roots:
        if r and (Path(r) / _RELATIVE / "robots").is_dir():
            return (Path(r) / _RELATIVE).resolve()
    return None


def resolve_uri(uri: str, package_map: dict, relative_to: Path, what: str) -> Path:
    """A file path for ``uri``: ``package://NAME/rest`` through ``package_map``, ``file://``
    or a plain path (relative to ``relative_to``). ValueError naming ``what`` otherwise."""
    if uri.startswith("package://"):
        name, _, rest = uri[len("package://"):].partition("/")
        if name not in package_map:
            raise ValueError(f"{what}: '{uri}' names the package '{name}', which is not in the package map; "
                             f"allowed: one of {sorted(package_map)} (add it to package_map)")
        return Path(package_map[name]) / rest
    if uri.startswith("file://"):
        return Path(uri[len("file://"):])
    if "://" in uri:
        raise ValueError(f"{what}: '{uri}' is not a local file; allowed: a path, file:// or package:// URL "
                         "(nothing is downloaded)")
    path = Path(uri)
    return path if path.is_absolute() else relative_to / path


def _mesh_elements(root: ET.Element, kind: str):
    """(element, attribute) of each mesh reference under the <visual> or <collision> elements (URDF
    ``<mesh filename=...>``, SDF ``<mesh><uri>...``)."""
    for element in root.iter(kind):
        for mesh in element.iter("mesh"):
            if mesh.get("filename") is not None:
                yield mesh, "filename"
            uri = mesh.find("uri")
            if uri is not None:
                yield uri, None


def _get(element, attribute) -> str:
    return element.get(attribute) if attribute else (element.text or "").strip()


def _set(element, attribute, value: str) -> None:
    if attribute:
        element.set(attribute, value)
    else:
        element.text = value


def drake_ready(model_file: Path, package_map: dict, field: str = "model") -> Path:
    """The cache folder holding ``model.<ext>``, ``model_visual.<ext>`` and ``model_ghost.<ext>``.

    Raises:
        ValueError: a mesh that cannot be found (the message names the model file and the mesh).
        RuntimeError: a conversion failed or the cache cannot be written (names the fix).
    """
    text = model_file.read_text()
    root = ET.fromstring(text)
    meshes: dict[str, Path] = {}
    for kind in ("visual", "collision"):
        for element, attribute in _mesh_elements(root, kind):
            uri = _get(element, attribute)
            path = resolve_uri(uri, package_map, model_file.parent, f"{field}: {model_file}: mesh")
            if not path.is_file():
                raise ValueError(f"{field}: {model_file}: mesh '{uri}' is not a file ({path}); allowed: "
                                 "meshes that exist (check package_map)")
            meshes[uri] = path.resolve()
    digest = hashlib.sha256(
        "\n".join([_FORMAT, text, *(f"{u}={p}" for u, p in sorted(meshes.items()))]).encode()
    ).hexdigest()[:16]
    target = cache_root() / "models" / f"{model_file.stem}-{digest}"
    if (target / f"model_ghost{model_file.suffix}").is_file():
        return target
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}-", dir=target.parent))
    except OSError as e:
        raise RuntimeError(f"cannot write the converted meshes into {target.parent} ({e}); "
                           "set XDG_CACHE_HOME to a writable folder") from None
    try:
        _convert(model_file, meshes, staging, target)
        try:
            os.rename(staging, target)
        except OSError:  # another process finished first: use its folder
            if not (target / f"model_ghost{model_file.suffix}").is_file():
                raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return target


def _convert(model_file: Path, meshes: dict, out: Path, final: Path) -> None:
    """Writes the three copies into ``out`` (their mesh paths point into ``final``)."""
    converted: dict[tuple[str, str], str] = {}

    def drake_mesh(uri: str, kind: str) -> str:
        source = meshes[uri]
        if source.suffix.lower() in _DRAKE_MESHES:
            return f"file://{source}"
        key = (str(source), kind)
        if key not in converted:
            stem = f"{len(converted):03d}_{source.stem}"
            (out / kind).mkdir(exist_ok=True)
            _to_obj(source, out / kind, stem, with_materials=kind == "visual")
            converted[key] = f"file://{final / kind / f'{stem}.obj'}"
        return converted[key]

    suffix = model_file.suffix
    full = ET.fromstring(model_file.read_text())
    for kind in ("visual", "collision"):
        for element, attribute in _mesh_elements(full, kind):
            _set(element, attribute, drake_mesh(_get(element, attribute), kind))
    _write(full, out / f"model{suffix}")
    for parent in list(full.iter()):
        for child in [c for c in parent if c.tag == "collision"]:
            parent.remove(child)
    _write(full, out / f"model_visual{suffix}")
    ghost = ET.fromstring(model_file.read_text())
    for link in ghost.iter("link"):
        collisions = [c for c in link if c.tag == "collision"]
        if not collisions:  # nothing coarse to draw: the link keeps its visuals
            for element, attribute in list(_mesh_elements(link, "visual")):
                _set(element, attribute, drake_mesh(_get(element, attribute), "visual"))
            continue
        for child in [c for c in link if c.tag == "visual"]:
            link.remove(child)
        for element, attribute in list(_mesh_elements(link, "collision")):
            _set(element, attribute, drake_mesh(_get(element, attribute), "collision"))
        for element in collisions:
            element.tag = "visual"  # the coarse collision shapes, drawn
            for child in [c for c in element if c.tag in ("surface", "laser_retro", "max_contacts")]:
                element.remove(child)
    _write(ghost, out / f"model_ghost{suffix}")


def _write(root: ET.Element, path: Path) -> None:
    ET.ElementTree(root).write(path, encoding="unicode", xml_declaration=True)


def _to_obj(source: Path, folder: Path, stem: str, *, with_materials: bool) -> None:
    try:
        import trimesh
        from trimesh.exchange.obj import export_obj
    except ImportError as e:
        raise RuntimeError(f"converting {source} needs trimesh and pycollada ({e}); install drake-aic's "
                           "dependencies (pip install drake-aic) and try again") from None
    try:
        if with_materials:
            scene = trimesh.load(source, force="scene")
            total = sum(len(g.faces) for g in scene.geometry.values())
            if total > VISUAL_TRIANGLE_BUDGET:  # each geometry keeps its share of the budget
                for geometry in scene.geometry.values():
                    keep = max(4, len(geometry.faces) * VISUAL_TRIANGLE_BUDGET // total)
                    if len(geometry.faces) > keep:
                        lighter = geometry.simplify_quadric_decimation(face_count=keep)
                        geometry.vertices, geometry.faces = lighter.vertices, lighter.faces
            text, files = export_obj(scene, mtl_name=f"{stem}.mtl", return_texture=True)
            (folder / f"{stem}.obj").write_text(text)
            for name, data in files.items():
                (folder / name).write_bytes(data)
        else:
            mesh = trimesh.load(source, force="mesh")
            (folder / f"{stem}.obj").write_text(export_obj(mesh, include_texture=False))
    except Exception as e:  # noqa: BLE001 (any reader failure gets the same clear message)
        raise RuntimeError(f"converting {source} into OBJ failed ({type(e).__name__}: {e}); check that trimesh "
                           "and pycollada are installed and the cache folder is writable") from e
