"""Bad URDFs: any file either loads as a sane chain or fails with a one-line UrdfError; entities
are never resolved, nothing outside the URDF's folder is read, a missing tool frame lists the
frames there are."""

from __future__ import annotations

import os
import tempfile
import time
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from somik.app.shared import SharedArm
from somik.config import config_from_dict
from somik.data import bundled_urdf
from somik.errors import SomikError, UrdfError
from somik.robot import Chain, MeshWarning, load_chain, load_urdf_model, resolve_mesh
from somik.robot import urdf as robot_urdf

BUNDLED = bundled_urdf().read_text(encoding="utf-8")
SECRET = "TOP-SECRET-4711"


def two_link(joint: str = "revolute", origin: str = "", extra: str = "", link_b: str = "") -> str:
    return f"""<robot name="m"><link name="a"/><link name="b">{link_b}</link>
<joint name="j" type="{joint}"><parent link="a"/><child link="b"/>{origin}<axis xyz="0 0 1"/>
<limit lower="-1" upper="1" velocity="1" effort="1"/></joint>{extra}</robot>"""


def mesh(filename: str) -> str:
    return f'<visual><geometry><mesh filename="{filename}"/></geometry></visual>'


def inertial(mass: str = "1", ixx: str = "0.1", rest: str = 'iyy="0.1" izz="0.1"') -> str:
    return (f'<inertial><mass value="{mass}"/><inertia ixx="{ixx}" ixy="0" ixz="0" iyz="0" '
            f"{rest}/></inertial>")


def assert_one_line(exc: BaseException) -> None:
    message = str(exc)
    assert message and "\n" not in message and "Traceback" not in message, repr(message)
    assert SECRET not in message


def assert_sane(chain: Chain) -> None:
    """What every loaded chain satisfies: finite geometry and inertia, unit axes, FK finite."""
    n = chain.n_joints
    assert n >= 1 and len(chain.frame_names) == n + 1
    assert chain.axes.shape == (n, 3)
    np.testing.assert_allclose(np.linalg.norm(chain.axes, axis=1), 1.0)
    for name in ("T_parent_joint", "T_last_tool", "mass", "com", "inertia"):
        assert np.isfinite(getattr(chain, name)).all(), name
    assert (chain.mass >= 0).all()
    assert not np.isnan(chain.lower).any() and (chain.lower <= chain.upper).all()
    assert (chain.velocity_limit > 0).all() and (chain.effort_limit > 0).all()
    q = np.zeros((2, n))
    assert np.isfinite(chain.fk(q)).all() and np.isfinite(chain.jacobian(q)).all()
    assert SECRET not in " ".join((*chain.joint_names, *chain.frame_names, chain.root_link))


def load_or_refuse(text: str | bytes, tool_frame: str = "tool_tip") -> Chain | None:
    """Write ``text`` to a fresh folder and load it; a UrdfError must be one line."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "arm.urdf"
        path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8", "replace"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MeshWarning)
            warnings.simplefilter("ignore", RuntimeWarning)
            try:
                chain = load_chain(path, tool_frame)
            except UrdfError as exc:
                assert_one_line(exc)
                return None
    assert_sane(chain)
    return chain


# --------------------------------------------------------------------------------------------
# Property tests


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, len(BUNDLED)))
def test_truncated_bundled_urdf_loads_or_is_refused(cut: int) -> None:
    chain = load_or_refuse(BUNDLED[:cut])
    if cut < len(BUNDLED) - 12:  # only a cut in the trailing whitespace/comment can load
        assert chain is None


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, len(BUNDLED) - 1), st.characters()), min_size=1,
                max_size=4))
def test_mutated_bundled_urdf_loads_or_is_refused(edits: list[tuple[int, str]]) -> None:
    text = list(BUNDLED)
    for i, c in edits:
        text[i] = c
    load_or_refuse("".join(text))


JUNK = st.one_of(
    st.sampled_from(["1e308", "-1e308", "nan", "inf", "-inf", "", "x", "0 0", "0 0 0",
                     "nan 0 1", "0 0 1 0", "1e-300 0 0", "-1", "0", "1 2"]),
    st.text(alphabet="0123456789.-e +naif", max_size=12),
)
NUMBER = st.floats(-3, 3, allow_nan=False).map(lambda x: f"{x:.6g}")
POSITIVE = st.floats(0.01, 10, allow_nan=False).map(lambda x: f"{x:.6g}")
VECTOR = st.lists(NUMBER, min_size=3, max_size=3).map(" ".join)


def sometimes_junk(good: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    """Mostly a valid attribute, one time in 40 anything (about half the files hold junk)."""
    return st.integers(0, 39).flatmap(lambda i: JUNK if i == 39 else good)


@st.composite
def random_urdfs(draw: st.DrawFn) -> tuple[str, str]:
    """A chain link0 -> ... -> linkK with random geometry, limits and inertia; any attribute may
    be junk, joints may be of any type and names may be wrong. Returns (text, tool frame)."""
    k = draw(st.integers(0, 5))
    names = [f"link{i}" for i in range(k + 1)]
    parts = []
    for name in names:
        body = ""
        if draw(st.booleans()):
            d = [draw(sometimes_junk(POSITIVE)) for _ in range(3)]
            body = (f'<inertial><origin xyz="{draw(sometimes_junk(VECTOR))}"/>'
                    f'<mass value="{draw(sometimes_junk(POSITIVE))}"/><inertia ixx="{d[0]}" '
                    f'ixy="0" ixz="0" iyy="{d[1]}" iyz="0" izz="{d[2]}"/></inertial>')
        parts.append(f'<link name="{name}">{body}</link>')
    kinds = st.sampled_from(["revolute"] * 12 + ["continuous", "fixed", "prismatic", "spin"])
    for i in range(k):
        lo, hi = sorted([draw(NUMBER), draw(NUMBER)])
        limit = (f'<limit lower="{draw(sometimes_junk(st.just(lo)))}" '
                 f'upper="{draw(sometimes_junk(st.just(hi)))}" '
                 f'velocity="{draw(sometimes_junk(POSITIVE))}" '
                 f'effort="{draw(sometimes_junk(POSITIVE))}"/>')
        parent = draw(sometimes_junk(st.just(names[i])))
        parts.append(
            f'<joint name="j{i}" type="{draw(kinds)}"><parent link="{parent}"/>'
            f'<child link="{names[i + 1]}"/><origin xyz="{draw(sometimes_junk(VECTOR))}" '
            f'rpy="{draw(sometimes_junk(VECTOR))}"/><axis xyz="{draw(sometimes_junk(VECTOR))}"/>'
            f"{limit if draw(st.integers(0, 7)) else ''}</joint>"
        )
    draw(st.randoms()).shuffle(parts)
    tool = draw(st.sampled_from([names[-1]] * 4 + ["tool_tip", names[0], "nowhere"]))
    return '<robot name="r">' + "".join(parts) + "</robot>", tool


@pytest.mark.slow
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_urdfs())
def test_any_small_urdf_loads_as_a_sane_chain_or_is_refused(case: tuple[str, str]) -> None:
    load_or_refuse(*case)


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=300))
def test_any_bytes_are_refused_in_one_line(data: bytes) -> None:
    assert load_or_refuse(data) is None


# --------------------------------------------------------------------------------------------
# Crafted files


@pytest.fixture
def secret(tmp_path: Path) -> Path:
    path = tmp_path / "secret.txt"
    path.write_text(SECRET, encoding="utf-8")
    return path


def entity_attacks(secret: Path) -> dict[str, str]:
    uri = secret.as_uri()
    return {
        "external general entity": f'<!DOCTYPE robot [<!ENTITY x SYSTEM "{uri}">]>'
        + two_link().replace('name="m"', 'name="&x;"'),
        "external entity in text": f'<!DOCTYPE robot [<!ENTITY x SYSTEM "{uri}">]>'
        + two_link(link_b="&x;"),
        "parameter entity": f'<!DOCTYPE robot [<!ENTITY % x SYSTEM "{uri}"> %x;]>' + two_link(),
        "billion laughs": '<!DOCTYPE robot [<!ENTITY a "aaaaaaaaaa">'
        + "".join(f'<!ENTITY {c} "{("&" + p + ";") * 10}">'
                  for p, c in zip("abcdefgh", "bcdefghi", strict=True))
        + "]>" + two_link().replace('name="m"', 'name="&i;"'),
    }


@pytest.mark.parametrize(
    "attack", ["external general entity", "external entity in text", "parameter entity",
               "billion laughs"],
)
def test_entity_declarations_are_refused_and_nothing_leaks(
    tmp_path: Path, secret: Path, attack: str
) -> None:
    path = tmp_path / "arm.urdf"
    path.write_text(entity_attacks(secret)[attack], encoding="utf-8")
    for load in (lambda: load_chain(path, "b"), lambda: load_urdf_model(path, load_meshes=True)):
        t0 = time.perf_counter()
        with pytest.raises(UrdfError, match="declares XML entities; they are not allowed") as info:
            load()
        assert time.perf_counter() - t0 < 5.0  # never expanded (10^9 characters otherwise)
        assert_one_line(info.value)
        assert info.value.__cause__ is None and SECRET not in repr(info.value.__context__)


@pytest.mark.parametrize(
    "wrap",
    [
        lambda uri: f'<!DOCTYPE robot SYSTEM "{uri}">' + two_link(),
        lambda uri: two_link(
            extra=f'<xi:include xmlns:xi="http://www.w3.org/2001/XInclude" href="{uri}" '
            'parse="text"/>'
        ),
        lambda uri: two_link(link_b=mesh(uri)),
    ],
    ids=["external DTD", "XInclude", "mesh file URI outside"],
)
def test_other_ways_to_pull_in_a_file_read_nothing(tmp_path: Path, secret: Path, wrap) -> None:
    folder = tmp_path / "robot"
    folder.mkdir()
    path = folder / "arm.urdf"
    path.write_text(wrap(secret.as_uri()), encoding="utf-8")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        chain = load_chain(path, "b")
        model = load_urdf_model(path, load_meshes=True)
    assert_sane(chain)
    assert SECRET not in repr(model.robot) and SECRET not in model.write_xml_string().decode()
    assert all(SECRET not in str(w.message) for w in caught)


@pytest.mark.parametrize(
    "filename",
    ["../secret.txt", "../../../../../../etc/passwd", "/etc/passwd", "file:///etc/passwd",
     "package://somik/../../../../../../etc/passwd", "package://other/../../secret.txt",
     "http://127.0.0.1:9/a.stl", "meshes/missing.stl", "link_to_secret.stl"],
)
def test_meshes_outside_the_folder_are_warned_about_and_left_out(
    tmp_path: Path, secret: Path, filename: str
) -> None:
    folder = tmp_path / "robot"
    (folder / "meshes").mkdir(parents=True)
    (folder / "link_to_secret.stl").symlink_to(secret)
    path = folder / "arm.urdf"
    path.write_text(two_link(link_b=mesh(filename)), encoding="utf-8")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        chain = load_chain(path, "b")
        model = load_urdf_model(path, load_meshes=True)
    assert_sane(chain)
    mesh_warnings = [str(w.message) for w in caught if issubclass(w.category, MeshWarning)]
    assert len(mesh_warnings) == 1 and filename in mesh_warnings[0]
    assert "left out" in mesh_warnings[0] and "\n" not in mesh_warnings[0]
    assert model.link_map["b"].visuals == []  # drawn without it


STL_TRIANGLE = (b"solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n"
                b"vertex 0 1 0\nendloop\nendfacet\nendsolid s\n")


def test_package_names_never_reach_past_the_roots(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """package:/// (no name) is not the file system's root; a folder above the URDF is no
    package by its folder name alone; a name like .. never climbs out of a package path."""
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    shared = tmp_path / "shared"
    folder = shared / "robot"
    folder.mkdir(parents=True)
    secret = shared / "secret.stl"
    secret.write_bytes(STL_TRIANGLE)
    searched = tmp_path / "search" / "pkgs"
    searched.mkdir(parents=True)
    names = [f"package:///{secret}", f"package:{secret}", "package://shared/secret.stl",
             "package://../secret.stl", "package://..%2f/secret.stl", "package://./secret.stl"]
    for name in names:
        assert resolve_mesh(name, folder, (searched,)) is None, name
    path = folder / "arm.urdf"
    path.write_text(two_link(link_b="".join(mesh(name) for name in names)), encoding="utf-8")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = load_urdf_model(path, load_meshes=True)
    mesh_warnings = [str(w.message) for w in caught if issubclass(w.category, MeshWarning)]
    assert len(mesh_warnings) == len(names)
    assert "names no package" in mesh_warnings[0]
    assert model.link_map["b"].visuals == []
    # the same folder is a package once a package.xml names it, or through the package path
    (shared / "package.xml").write_text("<package><name>shared</name></package>")
    assert resolve_mesh("package://shared/secret.stl", folder) == secret.resolve()
    (shared / "package.xml").unlink()
    assert resolve_mesh("package://shared/secret.stl", folder, (tmp_path,)) == secret.resolve()
    installed = tmp_path / "prefix" / "share" / "shared"  # an install prefix's share/NAME
    (installed / "robot").mkdir(parents=True)
    (installed / "a.stl").write_bytes(STL_TRIANGLE)
    assert resolve_mesh("package://shared/a.stl", installed / "robot") == (installed / "a.stl")


def zip_bomb(path: Path, member: str, expanded: int) -> Path:
    """A zip archive at ``path`` of one member ``member`` expanding to ``expanded`` spaces."""
    with (zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive,
          archive.open(member, "w", force_zip64=True) as out):
        for start in range(0, expanded, 1 << 20):
            out.write(b" " * min(1 << 20, expanded - start))
    return path


@pytest.fixture(scope="module")
def bomb_bytes(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """A zip of a few kilobytes expanding to one byte more than the mesh limit."""
    folder = tmp_path_factory.mktemp("bomb")
    return zip_bomb(folder / "bomb.zip", "model.dae", robot_urdf.MAX_MESH_BYTES + 1).read_bytes()


@pytest.mark.parametrize("name", ["bomb.dae", "bomb.zae", "bomb.3mf", "bomb.zip"])
def test_zip_based_meshes_are_bounded_by_what_they_expand_to(
    tmp_path: Path, name: str, bomb_bytes: bytes
) -> None:
    """A small zip (a zipped .dae, .zae, .3mf) expanding past the mesh limit is refused from its
    directory, before anything is expanded: one warning, the URDF loads without it."""
    limit = robot_urdf.MAX_MESH_BYTES
    bomb = tmp_path / name
    bomb.write_bytes(bomb_bytes)
    assert bomb.stat().st_size < limit // 100
    assert resolve_mesh(name, tmp_path) is None
    path = tmp_path / "arm.urdf"
    path.write_text(two_link(link_b=mesh(name)), encoding="utf-8")
    started = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = load_urdf_model(path, load_meshes=True)
    assert time.perf_counter() - started < 5  # expanding and parsing it takes far longer
    mesh_warnings = [str(w.message) for w in caught if issubclass(w.category, MeshWarning)]
    assert len(mesh_warnings) == 1 and f"expanding to {limit + 1} bytes" in mesh_warnings[0]
    assert model.link_map["b"].visuals == []
    small = zip_bomb(tmp_path / f"small-{name}", "model.dae", 1000)  # within the limit: found
    assert resolve_mesh(small.name, tmp_path) == small.resolve()


def test_meshes_compressed_without_a_directory_are_refused(tmp_path: Path) -> None:
    for name in ("mesh.stl.bz2", "mesh.tar.gz"):
        (tmp_path / name).write_bytes(b"compressed")
        assert resolve_mesh(name, tmp_path) is None, name


def test_a_mesh_inside_the_folder_is_kept(tmp_path: Path) -> None:
    folder = tmp_path / "robot"
    (folder / "meshes").mkdir(parents=True)
    stl = Path(os.fspath(bundled_urdf())).parent.parent / "assets" / "meshes" / "hand.stl"
    (folder / "meshes" / "hand.stl").write_bytes(stl.read_bytes())
    path = folder / "arm.urdf"
    path.write_text(two_link(link_b=mesh("meshes/hand.stl")), encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshWarning)
        model = load_urdf_model(path, load_meshes=True)
    assert len(model.link_map["b"].visuals) == 1


BOX = '<visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual>'


@pytest.mark.parametrize(
    ("filename", "content", "why"),
    [
        ("link.stl", b"this is text, not a mesh\n", "holds no mesh geometry"),
        ("notes.txt", b"a .txt named as a mesh\n", "cannot be read as a mesh"),
        ("broken.stl", bytes(80) + (10**6).to_bytes(4, "little") + bytes(50),
         "holds no mesh geometry"),  # a binary STL header promising 10^6 triangles, then 50 B
        ("empty.obj", b"", "holds no mesh geometry"),
    ],
    ids=["text.stl", "txt", "truncated.stl", "empty.obj"],
)
def test_an_unreadable_mesh_inside_the_folder_is_warned_about_once_and_left_out(
    tmp_path: Path, filename: str, content: bytes, why: str
) -> None:
    """The file is where a mesh may be but is no mesh: one MeshWarning, the arm loads without
    that visual (twice named: still one warning), the rest is drawn; the app shows the warning."""
    (tmp_path / filename).write_bytes(content)
    path = tmp_path / "arm.urdf"
    path.write_text(two_link(link_b=mesh(filename) + BOX + mesh(filename)), encoding="utf-8")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = load_urdf_model(path, load_meshes=True)
    mesh_warnings = [str(w.message) for w in caught if issubclass(w.category, MeshWarning)]
    assert len(mesh_warnings) == 1, mesh_warnings
    assert filename in mesh_warnings[0] and why in mesh_warnings[0]
    assert "left out" in mesh_warnings[0] and "\n" not in mesh_warnings[0]
    assert [v.geometry.box is not None for v in model.link_map["b"].visuals] == [True]
    assert len(model.scene.geometry) == 1  # the box: drawn without the mesh
    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshWarning)  # kinematics reads no mesh: no warning
        assert len(load_urdf_model(path, load_meshes=False).link_map["b"].visuals) == 3
    arm = SharedArm.load(config_from_dict({"robot": {"urdf": str(path), "tool_frame": "b"}}))
    about_meshes = [w for w in arm.warnings if "mesh" in w]  # (and one: no default path)
    assert arm.setup.urdf_model is not None
    assert len(about_meshes) == 1 and filename in about_meshes[0]


def test_a_huge_joint_origin_is_one_line_without_overflow_warnings(tmp_path: Path) -> None:
    """An origin of 1e308 m is finite but overflows every transform: refused on reading, before
    anything computes with it (no RuntimeWarning first)."""
    path = tmp_path / "arm.urdf"
    path.write_text(two_link(origin='<origin xyz="1e308 1e308 0" rpy="1 1 1"/>'),
                    encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(UrdfError, match=r"origin xyz \[1e\+308, 1e\+308, 0.0\] m; each "
                           r"coordinate must be a number within 10000 m") as info:
            load_chain(path, "b")
    assert_one_line(info.value)


@pytest.mark.parametrize(
    ("text", "tool", "message"),
    [
        (two_link(), "gripper", "tool frame 'gripper' is not a link of .*; links: a, b"),
        (two_link(joint="fixed"), "b", "from 'a' to 'b' .* has no revolute or continuous joint"),
        (two_link(joint="prismatic"), "b", "is prismatic; supported joint types: revolute"),
        ('<robot name="m"><link name="a"/></robot>', "a", "has no revolute or continuous joint"),
        ('<robot name="m"/>', "tool_tip", "one root link; it has 0 roots"),
        (two_link(origin='<origin xyz="nan 0 0"/>'), "b", "has a non-finite origin"),
        (two_link(origin='<origin rpy="a b c"/>'), "b", "not a valid URDF: ValueError"),
        (two_link().replace('xyz="0 0 1"', 'xyz="0 1"'), "b", "must be a nonzero vector of 3"),
        (two_link().replace('xyz="0 0 1"', 'xyz="0 0 0"'), "b", "must be a nonzero vector"),
        (two_link().replace('upper="1"', 'upper="nan"'), "b", "need lower <= upper"),
        (two_link().replace('upper="1"', 'upper="-2"'), "b", "need lower <= upper"),
        (two_link().replace('velocity="1"', 'velocity="-1"'), "b", "both must be > 0"),
        (two_link(link_b=inertial(mass="nan")), "b", "link 'b' has mass nan"),
        (two_link(link_b=inertial(mass="-2")), "b", "link 'b' has mass -2"),
        (two_link(link_b=inertial(ixx="inf")), "b", "non-finite inertial origin or inertia"),
        (two_link(link_b=inertial(mass="1e308").replace("<mass", '<origin xyz="0 0 2"/><mass')),
         "b", "overflow when combined"),  # found by hypothesis: finite mass, infinite com
        (two_link(link_b=inertial(ixx="-1")), "b", "must be positive semi-definite"),
        (two_link(link_b=inertial(rest='iyy="0.1" izz="-0.2"')), "b", "no negative principal"),
        (two_link(extra='<joint name="k" type="fixed"><parent link="b"/><child link="b"/>'
                  "</joint>"), "b", "is the child of two joints"),
        ("<robot name='m'>" + "<a>" * 300 + "</a>" * 300 + "</robot>", "b", "not well-formed"),
        (two_link()[:-20], "b", "not well-formed XML"),
        ("", "b", "not well-formed XML"),
        ('<sdf version="1.6"/>', "b", "root element <sdf>; expected <robot>"),
    ],
    ids=lambda v: v[:40] if isinstance(v, str) else str(v),
)
def test_crafted_bad_urdfs_say_what_is_wrong(
    tmp_path: Path, text: str, tool: str, message: str
) -> None:
    path = tmp_path / "arm.urdf"
    path.write_text(text, encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(UrdfError, match=message) as info:
            load_chain(path, tool)
    assert_one_line(info.value)


def test_missing_tool_frame_lists_every_frame_of_the_bundled_arm() -> None:
    with pytest.raises(UrdfError) as info:
        load_chain(bundled_urdf(), "gripper")
    model = load_urdf_model(bundled_urdf())
    listed = str(info.value).split("links: ", 1)[1].split(", ")
    assert sorted(listed) == sorted(model.link_map)


@pytest.mark.parametrize(
    ("where", "message"),
    [("missing.urdf", "does not exist"), (".", "is a directory"),
     ("/dev/zero", "is not a regular file"), ("bad\0name.urdf", "contains a NUL character")],
)
def test_bad_urdf_paths(tmp_path: Path, where: str, message: str) -> None:
    path = where if where.startswith("/") or "\0" in where else tmp_path / where
    with pytest.raises(UrdfError, match=message) as info:
        load_chain(path)
    assert_one_line(info.value)


def test_unreadable_urdf_is_one_line(tmp_path: Path) -> None:
    if os.geteuid() == 0:
        pytest.skip("root reads any file")
    path = tmp_path / "arm.urdf"
    path.write_text(two_link(), encoding="utf-8")
    path.chmod(0)
    with pytest.raises(UrdfError, match="cannot read URDF"):
        load_chain(path, "b")


def test_errors_are_somik_errors() -> None:
    assert issubclass(UrdfError, SomikError) and issubclass(SomikError, ValueError)
