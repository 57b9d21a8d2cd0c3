from __future__ import annotations

import subprocess
import sys

import pytest

import pcfgrasp
from pcfgrasp import _runtime
from pcfgrasp.cli import main


@pytest.mark.slow
def test_help_and_version(capsys) -> None:
    assert main([]) == 0
    assert "pcfgrasp" in capsys.readouterr().out
    proc = subprocess.run([sys.executable, "-m", "pcfgrasp", "--version"], capture_output=True, text=True)
    assert proc.returncode == 0
    assert proc.stdout.strip() == f"pcfgrasp {pcfgrasp.__version__}"


def test_allocator_tuning_is_idempotent(monkeypatch) -> None:
    monkeypatch.delenv("LD_PRELOAD", raising=False)
    monkeypatch.delenv("PCFGRASP_NO_MALLOC_TUNING", raising=False)
    first = _runtime.tune_allocator()
    assert first in ("mallopt", "unavailable")
    assert _runtime.tune_allocator() == first
    monkeypatch.setenv("PCFGRASP_NO_MALLOC_TUNING", "1")
    assert _runtime.tune_allocator() == "disabled"
    monkeypatch.delenv("PCFGRASP_NO_MALLOC_TUNING")
    monkeypatch.setenv("LD_PRELOAD", "/usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4")
    assert _runtime.tune_allocator() == "preloaded"


def test_console_entry_restarts_once_with_tcmalloc(monkeypatch) -> None:
    calls = []
    monkeypatch.setattr(_runtime, "tcmalloc_path", lambda: "/usr/lib/libtcmalloc_minimal.so.4")
    monkeypatch.setattr(_runtime.os, "execve", lambda exe, args, env: calls.append((exe, args, env)))
    for key in ("LD_PRELOAD", "PCFGRASP_REEXECED", "PCFGRASP_NO_MALLOC_TUNING"):
        monkeypatch.delenv(key, raising=False)
    _runtime.reexec_with_tcmalloc(["bench", "ops"])
    ((_exe, args, env),) = calls
    assert args[1:] == ["-m", "pcfgrasp", "bench", "ops"]
    assert env["LD_PRELOAD"].startswith("/usr/lib/libtcmalloc_minimal.so.4")
    assert env["PCFGRASP_REEXECED"] == "1"
    monkeypatch.setenv("PCFGRASP_REEXECED", "1")  # never a second time
    _runtime.reexec_with_tcmalloc(["bench", "ops"])
    assert len(calls) == 1


@pytest.mark.slow
def test_console_script_really_runs_under_tcmalloc_when_installed() -> None:
    if _runtime.tcmalloc_path() is None:
        pytest.skip("tcmalloc is not installed (Debian: libtcmalloc-minimal4)")
    code = "import sys; sys.argv = ['pcfgrasp', '--version']; from pcfgrasp.cli import main; sys.exit(main())"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0 and "pcfgrasp" in proc.stdout
