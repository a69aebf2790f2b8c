"""The one loader of generated modules (flightsamp.sensitivity.codegen), used by the core engine and both simulators."""

import sys
import threading

import pytest

from flightsamp.sensitivity import codegen


def test_cache_dir_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("FLIGHTSAMP_CACHE_DIR", str(tmp_path / "k"))
    assert codegen.cache_dir() == tmp_path / "k" and (tmp_path / "k").is_dir()


def test_digest_names_the_content():
    assert codegen.digest("a") == codegen.digest("a") and codegen.digest("a") != codegen.digest("b")
    assert len(codegen.digest("a")) == 16
    # the same name in every process and on every machine (the kernel cache is shared): SHA-256's, not hash()'s
    assert codegen.digest("a") == "ca978112ca1bbdca"


def test_load_generated_writes_once_imports_and_registers(tmp_path):
    path = tmp_path / "gen_x.py"
    calls = []

    def generate():
        calls.append(1)
        return "VALUE = 42\n"

    m = codegen.load_generated(path, generate, "flightsamp_test")
    assert m.VALUE == 42 and sys.modules["flightsamp_test_gen_x"] is m and calls == [1]
    assert not list(tmp_path.glob("*.tmp"))                       # written through a temporary file, then replaced
    path.write_text("VALUE = 7\n")                                 # an existing file is imported, never regenerated
    assert codegen.load_generated(path, generate, "flightsamp_test").VALUE == 7 and calls == [1]


def test_announce_only_when_numba_has_not_cached_the_module(tmp_path, caplog):
    path = tmp_path / "gen_y.py"
    with caplog.at_level("INFO", logger="flightsamp"):
        codegen.load_generated(path, lambda: "", "flightsamp_test", ("the test kernels", 1.0))
    assert any("compiling the test kernels" in r.getMessage() for r in caplog.records)
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "gen_y.f-1.py312.nbi").write_text("")
    caplog.clear()
    with caplog.at_level("INFO", logger="flightsamp"):
        codegen.load_generated(path, lambda: "", "flightsamp_test", ("the test kernels", 1.0))
    assert not any("compiling" in r.getMessage() for r in caplog.records)


def test_numba_cached_finds_the_cache_in_numba_cache_dir(tmp_path, monkeypatch):
    from numba.core import config

    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path / "numba-cache"))
    path = tmp_path / "gen" / "gen_z.py"
    path.parent.mkdir()
    path.write_text("import numba\n\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n")
    assert not codegen.numba_cached(path)
    assert codegen.import_path(path, "flightsamp_test").twice(1.5) == 3.0      # compiled, index written under CACHE_DIR
    assert not (path.parent / "__pycache__").exists()
    assert codegen.numba_cached(path)


def test_module_cache_builds_each_key_once_across_threads():
    cache, built = codegen.ModuleCache(), []

    def build():
        built.append(1)
        return object()

    out = []
    threads = [threading.Thread(target=lambda: out.append(cache.get("k", build))) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(built) == 1 and all(o is out[0] for o in out)
    assert cache.get("other", build) is not out[0] and len(built) == 2


@pytest.mark.parametrize("build", ["flightsamp.sensitivity.kernels", "flightsamp.sim.kernels", "flightsamp.sim.diff_drive"])
def test_every_generator_goes_through_the_one_loader(build):
    """Contract: each code generator keeps its modules in a codegen.ModuleCache (no private loader)."""
    import importlib

    mod = importlib.import_module(build)
    assert isinstance(mod._modules, codegen.ModuleCache)
    assert not hasattr(mod, "_loaded") and "importlib" not in vars(mod)
