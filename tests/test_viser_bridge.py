"""What somik reaches of viser beyond its public API: only through somik.app.viser_bridge, and
checked before serving."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
import viser
import viser.infra
import viser.infra._async_message_buffer
import viser.infra._infra

from somik.app import viser_bridge
from somik.cli import run

SRC = Path(__file__).resolve().parents[1] / "src" / "somik"
VISER = Path(viser.__file__).resolve().parent


def _viser_private_names() -> set[str]:
    """Every private name viser's own source defines or sets (``self._x``, ``def _x``,
    ``class _x``, ``_x =``)."""
    names: set[str] = set()
    for path in VISER.rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        names |= set(re.findall(r"(?:self\.|def |class |^\s*)(_[A-Za-z]\w*)\b", text, re.M))
    return {n for n in names if not n.startswith("__")}


def test_this_viser_has_every_member_somik_reaches() -> None:
    assert viser_bridge.missing(lecture=True) == []
    viser_bridge.check(lecture=True)  # no error


def test_members_set_in_constructors_are_found_and_absent_ones_are_not() -> None:
    server = viser.infra.WebsockServer("127.0.0.1", 0)  # constructed, not started
    assert isinstance(server._live_connections, dict)
    assert viser_bridge.has_member("viser.infra._infra:WebsockServer", "_live_connections")
    assert viser_bridge.has_member("viser._viser:ClientHandle", "_websock_connection")
    assert viser_bridge.has_member(
        "viser.infra._async_message_buffer:AsyncMessageBuffer", "generator_cursors")
    assert not viser_bridge.has_member("viser._viser:ClientHandle", "_no_such_member")
    assert viser_bridge.has_member("viser._messages", "GuiUpdateMessage")
    assert not viser_bridge.has_member("viser._no_such_module:Thing", "x")
    assert not viser_bridge.has_member("viser.infra._infra:NoSuchClass", "x")


def test_a_live_server_has_the_members_read_from_source() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        assert server.get_event_loop() is server._websock_server._background_event_loop
        assert viser_bridge.broadcast_buffer(server) is server._websock_server._broadcast_buffer
        assert viser_bridge.socket(server, 12345) is None  # no such tab
    finally:
        server.stop()


def test_serve_lecture_refuses_in_one_line_without_a_member_it_needs(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delattr(viser.infra._infra, "_append_aligned_buffers")  # a lecture's need
    assert [name for name, _ in viser_bridge.missing(lecture=True)] == [
        "_infra._append_aligned_buffers"]
    assert viser_bridge.missing(lecture=False) == []  # a server without --lecture still runs
    capsys.readouterr()
    assert run(["serve", "--lecture", "--port", "0", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("somik: error: somik serve --lecture needs viser's "
                          "_infra._append_aligned_buffers (viser's frame layout") \
        and err.count("\n") == 1
    assert viser.__version__ in err and viser_bridge.BUILT_FOR in err


def test_serve_refuses_in_one_line_without_the_dispatch_it_wraps(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delattr(viser.infra._infra.WebsockMessageHandler, "_handle_incoming_message")
    capsys.readouterr()
    assert run(["serve", "--port", "0", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "WebsockMessageHandler._handle_incoming_message" in err and err.count("\n") == 1
    assert "somik was built for viser>=1.1.0,<1.2" in err


def test_no_module_but_the_bridge_touches_a_viser_private_member() -> None:
    private = _viser_private_names()
    assert {"_websock_connection", "_websock_server", "_live_connections",
            "_broadcast_buffer", "_background_event_loop"} <= private
    found = []
    for path in sorted(SRC.rglob("*.py")):
        if path.name == "viser_bridge.py":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            where = f"{path.relative_to(SRC)}:{getattr(node, 'lineno', 0)}"
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("viser"):
                parts = [*node.module.split("."), *(a.name for a in node.names)]
                if any(p.startswith("_") for p in parts):
                    found.append(f"{where} from {node.module} import ...")
            elif isinstance(node, ast.Import):
                found += [f"{where} import {a.name}" for a in node.names
                          if a.name.startswith("viser") and "._" in a.name]
            elif (isinstance(node, ast.Attribute) and node.attr in private
                    and not (isinstance(node.value, ast.Name)
                             and node.value.id in ("self", "cls"))):
                found.append(f"{where} .{node.attr}")
    assert found == []


def test_every_message_class_somik_uses_is_checked() -> None:
    listed = {name for m in viser_bridge.MEMBERS if m.owner == "viser._messages"
              for name in m.names}
    used = set()
    for path in SRC.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in ("messages", "viser_messages")
                    and node.attr[0].isupper()):
                used.add(node.attr)
    assert len(used) >= 10 and used <= listed, used - listed
