"""The client tests cannot go quietly missing in CI (a failed MAVProxy or MAVSDK install that
`.ci/run` swallowed with `|| echo` would skip them): tests.helpers.clients fails a
test whose client is missing when CI=true, skips it otherwise; .ci/run installs the clients
with the documented command and no fallback."""

from __future__ import annotations

import re

import pytest

from tests.helpers import ROOT
from tests.helpers.clients import INSTALL, require


def test_missing_client_fails_in_ci_and_skips_elsewhere(monkeypatch) -> None:
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="no_such_client_xyz not installed"):
        require("no_such_client_xyz")
    monkeypatch.delenv("CI")
    with pytest.raises(pytest.skip.Exception, match=f"`{INSTALL}` installs"):
        require("no_such_client_xyz")
    require("pymavlink")  # installed: nothing happens


def test_ci_installs_the_clients_without_a_fallback() -> None:
    script = (ROOT / ".ci" / "run").read_text()
    lines = [line.strip() for line in script.splitlines() if not line.lstrip().startswith("#")]
    assert "make clients" in lines and 'export CI="${CI:-true}"' in lines
    assert "set -euo pipefail" in lines
    clients = [line for line in lines if re.search(r"mavproxy|mavsdk|make clients", line, re.I)]
    assert clients == ["make clients"], clients  # no other install, no `|| echo` fallback
    makefile = (ROOT / "Makefile").read_text()
    assert "--no-deps $(MAVPROXY)" in makefile and "MAVPROXY := mavproxy==1.8.75" in makefile
    assert "mavsdk==4.1.0" in makefile and "pyserial==" in makefile
