"""The Panda description made Drake-ready once, offline, in a user cache folder.

The PyPI package ``example-robot-data`` ships the Panda (franka_ros's
description) with ``.dae`` visual and ``.stl`` collision meshes. Drake's SceneGraph
refuses ``.stl`` collision meshes ("MakeConvexHull only applies to .obj, .vtk, and
.gltf meshes") and Meshcat drops the materials of ``.dae`` files, so
:func:`panda_description` converts every mesh once with trimesh (pycollada reads
the ``.dae``) into Wavefront OBJ (the visual ones with their MTL materials, which
keep the Panda's white and black), and writes the URDFs that Drake's ``Parser``
reads. The visual meshes are made lighter on the way (:func:`_lighten`): their shared
corners merged (the ``.dae`` files repeat a vertex for every triangle that uses it), half
of their triangles removed by quadric decimation (fast-simplification), coordinates
written to 10 µm. Drawn, they look the same at a viewer's scale, and a replay that
embeds them is a third of the size (16 MB of OBJ text become 2 MB); only drawing uses
them (contact uses the collision meshes, and an undrawn plant has no geometry at all):

* ``panda.urdf``: the robot as shipped, with its meshes pointing at the converted
  OBJ files through the package ``drake_aic_panda`` (see :data:`PACKAGE`), the two
  prismatic finger joints turned ``fixed`` (the controlled arm has exactly 7 DoF;
  the fingers' masses stay on the hand), and the ROS ``<safety_controller>`` soft
  limits dropped (Drake ignores them, with a warning).
* ``panda_visual.urdf``: the same without collision geometry, for a plant that is
  drawn but needs no contact queries (each step of a plant with proximity geometry
  pays for SceneGraph's collision queries).
* ``panda_ghost.urdf``: visual geometry only, drawn with the coarse collision meshes
  (about 150 vertices a link, against thousands), for the translucent belief and goal
  arms drawn beside the real one: they stay light in a Meshcat replay. The base
  ``panda_link0``, which never moves, is left out of it (the real arm's base shows).

The folder is ``$XDG_CACHE_HOME/drake-aic/panda-<example-robot-data version>-<format>``
(``~/.cache`` when ``XDG_CACHE_HOME`` is unset). It is built in a temporary folder
beside it and renamed into place, so concurrent processes (sweep workers) never see
half a conversion, and it is never committed. Nothing is downloaded.
"""

from __future__ import annotations

import importlib.metadata
import os
import shutil
import sys
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

__all__ = ["PACKAGE", "cache_root", "is_converted", "panda_description", "panda_source_dir"]

#: The package name under which the converted model is registered with Drake's PackageMap.
PACKAGE = "drake_aic_panda"

# Bump when the conversion's output changes, so old caches are not reused.
_FORMAT = "obj4"
#: The fraction of each visual mesh's triangles kept by the decimation (meshes under
#: :data:`_SMALL_MESH` triangles are kept whole), and the decimals of the written coordinates (m).
_KEEP_TRIANGLES = 0.5
_SMALL_MESH = 200
_DIGITS = 5
_DISTRIBUTION = "example-robot-data"
_SOURCE_RELATIVE = Path("cmeel.prefix/share/example-robot-data/robots/panda_description")
_SOURCE_PACKAGE = "package://example-robot-data/robots/panda_description/meshes/"


def panda_source_dir() -> Path:
    """``panda_description/`` inside the installed ``example-robot-data`` package.

    Raises:
        FileNotFoundError: the package (or its Panda URDF) is not installed.
    """
    candidates: list[Path] = []
    try:
        dist = importlib.metadata.distribution(_DISTRIBUTION)
        for f in dist.files or ():
            if str(f).replace("\\", "/").endswith(f"{_SOURCE_RELATIVE.as_posix()}/urdf/panda.urdf"):
                candidates.append(Path(dist.locate_file(f)).parent.parent)
    except importlib.metadata.PackageNotFoundError:
        pass
    roots = [sysconfig.get_paths().get(k) for k in ("purelib", "platlib")] + list(sys.path)
    candidates += [Path(r) / _SOURCE_RELATIVE for r in roots if r]
    for c in candidates:
        if (c / "urdf" / "panda.urdf").is_file():
            return c.resolve()
    raise FileNotFoundError(
        f"panda.urdf not found: install the PyPI package '{_DISTRIBUTION}' "
        f"(expected <site-packages>/{_SOURCE_RELATIVE.as_posix()}/urdf/panda.urdf)"
    )


def cache_root() -> Path:
    """``$XDG_CACHE_HOME/drake-aic`` (``~/.cache/drake-aic`` when it is unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "drake-aic"


def _source_version() -> str:
    try:
        return importlib.metadata.version(_DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _target() -> Path:
    return cache_root() / f"panda-{_source_version()}-{_FORMAT}"


def is_converted() -> bool:
    """Whether the Drake-ready Panda is already in the cache (else the next run converts it)."""
    return (_target() / "panda.urdf").is_file()


def panda_description() -> Path:
    """The folder holding the Drake-ready ``panda.urdf`` and ``panda_ghost.urdf``.

    Converts the meshes on first use (a few seconds) and reuses the folder after.

    Raises:
        FileNotFoundError: ``example-robot-data`` is not installed.
        RuntimeError: the conversion failed (the message names the mesh, the cache
            folder and the fix).
    """
    source = panda_source_dir()
    target = _target()
    if (target / "panda.urdf").is_file():
        return target
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}-", dir=target.parent))
    except OSError as e:
        raise RuntimeError(
            f"cannot write the converted Panda meshes into {target.parent} ({e}); "
            "set XDG_CACHE_HOME to a writable folder"
        ) from None
    try:
        _convert(source, staging)
        try:
            os.rename(staging, target)
        except OSError:  # another process finished first: use its folder
            if not (target / "panda.urdf").is_file():
                raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return target


def _convert(source: Path, out: Path) -> None:
    try:
        __import__("fast_simplification")  # trimesh's quadric decimation needs it
        import trimesh
        from trimesh.exchange.obj import export_obj
    except ImportError as e:
        raise RuntimeError(
            f"converting the Panda meshes needs trimesh, pycollada and fast-simplification ({e}); install drake-aic's "
            "dependencies (pip install drake-aic) and try again"
        ) from None
    (out / "visual").mkdir()
    (out / "collision").mkdir()
    for kind, pattern in (("visual", "*.dae"), ("collision", "*.stl")):
        for mesh_file in sorted((source / "meshes" / kind).glob(pattern)):
            stem = mesh_file.stem
            try:
                if kind == "visual":
                    scene = _lighten(trimesh.load(mesh_file, force="scene"))
                    text, files = export_obj(scene, mtl_name=f"{stem}.mtl", return_texture=True, digits=_DIGITS)
                    (out / "visual" / f"{stem}.obj").write_text(text)
                    for name, data in files.items():
                        (out / "visual" / name).write_bytes(data)
                else:
                    mesh = trimesh.load(mesh_file, force="mesh")
                    (out / "collision" / f"{stem}.obj").write_text(export_obj(mesh, include_texture=False))
            except Exception as e:  # noqa: BLE001 (any reader failure gets the same clear message)
                raise RuntimeError(
                    f"converting {mesh_file} into {out.parent} failed ({type(e).__name__}: {e}); "
                    "check that trimesh, pycollada and fast-simplification are installed and the folder is writable"
                ) from e
    urdf = ET.parse(source / "urdf" / "panda.urdf")
    _point_meshes(urdf, {"visual": "visual", "collision": "collision"})
    _fix_fingers(urdf)
    _drop_safety_controllers(urdf)
    urdf.write(out / "panda.urdf", encoding="unicode", xml_declaration=True)
    for link in urdf.getroot().iter("link"):
        for collision in link.findall("collision"):
            link.remove(collision)
    urdf.write(out / "panda_visual.urdf", encoding="unicode", xml_declaration=True)
    ghost = ET.parse(source / "urdf" / "panda.urdf")
    for link in ghost.getroot().iter("link"):
        if link.get("name") == "panda_link0":  # the fixed base: the real arm's is drawn
            for collision in link.findall("collision"):
                link.remove(collision)
        for visual in link.findall("visual"):
            link.remove(visual)
        for collision in link.findall("collision"):
            collision.tag = "visual"  # the coarse collision shapes, drawn
    _point_meshes(ghost, {"visual": "collision"})
    _fix_fingers(ghost)
    _drop_safety_controllers(ghost)
    ghost.write(out / "panda_ghost.urdf", encoding="unicode", xml_declaration=True)


def _lighten(scene):
    """Each geometry of a visual mesh ``scene`` with its repeated corners merged and, when it
    has more than :data:`_SMALL_MESH` triangles, :data:`_KEEP_TRIANGLES` of them kept by
    quadric decimation (its material is kept)."""
    for geometry in scene.geometry.values():
        geometry.merge_vertices(merge_tex=True, merge_norm=True)
        if len(geometry.faces) > _SMALL_MESH:
            lighter = geometry.simplify_quadric_decimation(percent=_KEEP_TRIANGLES)
            geometry.vertices, geometry.faces = lighter.vertices, lighter.faces
    return scene


def _point_meshes(urdf: ET.ElementTree, folders: dict) -> None:
    """Points each <visual>/<collision> mesh at its converted OBJ in ``folders[tag]``."""
    for tag, folder in folders.items():
        for element in urdf.getroot().iter(tag):
            for mesh in element.iter("mesh"):
                uri = mesh.get("filename", "")
                if not uri.startswith(_SOURCE_PACKAGE):
                    raise RuntimeError(f"unexpected mesh URI {uri!r} in the Panda URDF of {_DISTRIBUTION}")
                mesh.set("filename", f"package://{PACKAGE}/{folder}/{Path(uri).stem}.obj")


def _fix_fingers(urdf: ET.ElementTree) -> None:
    """Turns the two prismatic finger joints into fixed joints (fingers closed)."""
    fingers = [j for j in urdf.getroot().iter("joint") if j.get("name", "").startswith("panda_finger_joint")]
    if len(fingers) != 2:
        raise RuntimeError(f"expected 2 finger joints in the Panda URDF of {_DISTRIBUTION}, found {len(fingers)}")
    for joint in fingers:
        joint.set("type", "fixed")
        for child in list(joint):
            if child.tag not in ("parent", "child", "origin"):
                joint.remove(child)


def _drop_safety_controllers(urdf: ET.ElementTree) -> None:
    """Removes <safety_controller> (Franka's soft limits for ROS; Drake ignores it with a warning)."""
    for joint in urdf.getroot().iter("joint"):
        for child in joint.findall("safety_controller"):
            joint.remove(child)
