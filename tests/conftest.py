"""Shared fixtures: the default configuration, the bundled arm and the paper's path, and a
running server.

A module that needs a server with other settings overrides ``app_config`` (the configuration
the server starts with) or ``app_options`` (the other keyword arguments of
:class:`somik.app.App`) with a module-scoped fixture of the same name.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from somik.config import PathConfig, SomikConfig
from somik.path import PtpPath
from somik.robot import Chain, load_chain


@pytest.fixture
def config() -> SomikConfig:
    """The default configuration (the paper's scenario)."""
    return SomikConfig()


@pytest.fixture(scope="session")
def chain() -> Chain:
    """The bundled arm of the paper (a chain is immutable: its arrays are read-only)."""
    return load_chain()


@pytest.fixture(scope="session")
def paper_path() -> PtpPath:
    """The paper's PTP line (the default path)."""
    return PtpPath.from_config(PathConfig())


@pytest.fixture(scope="module")
def app_config() -> SomikConfig:
    """The configuration the module's server starts with."""
    return SomikConfig()


@pytest.fixture(scope="module")
def app_options() -> dict[str, Any]:
    """The module's server's other options (keyword arguments of :class:`somik.app.App`)."""
    return {}


@pytest.fixture(scope="module")
def app(app_config: SomikConfig, app_options: dict[str, Any]) -> Iterator[Any]:
    """A real server on a free port of 127.0.0.1, one per test module, stopped after it."""
    from somik.app import App  # viser: only the modules that serve import it

    server = App(app_config, host="127.0.0.1", port=0, **app_options)
    try:
        yield server
    finally:
        server.stop()
