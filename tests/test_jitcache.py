"""The numba cache guard: a changed kernel source purges every cached kernel."""

import steadyaim._jitcache as jc


def test_changed_source_purges_cache(tmp_path, monkeypatch):
    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    src = pkg / "k.py"
    src.write_text("import numba\n")
    (pkg / "plain.py").write_text("x = 1\n")
    cached = pkg / "__pycache__" / "k.f-1.py311.nbi"
    monkeypatch.setattr(jc, "_PKG", pkg)
    monkeypatch.setattr(jc, "_STAMP", pkg / "__pycache__" / "numba-sources.sha1")
    assert [p.name for p in jc._kernel_sources()] == ["k.py"]
    assert jc.purge_stale_cache()  # no stamp yet
    cached.write_text("machine code")
    assert not jc.purge_stale_cache()  # nothing changed: cache kept
    assert cached.exists()
    (pkg / "plain.py").write_text("x = 2\n")  # not a kernel module
    assert not jc.purge_stale_cache()
    src.write_text("import numba\n# edited\n")
    assert jc.purge_stale_cache()
    assert not cached.exists()
