"""The compilation-cache folder is keyed to the CPU and the jaxlib build (XLA:CPU code is host-specific)."""

from wbqp_jax import compile_cache as cc


def test_cache_folder_depends_on_cpu_and_root(tmp_path, monkeypatch):
    a = cc.cache_dir(tmp_path)
    assert a.parent == tmp_path and a == cc.cache_dir(tmp_path)  # deterministic
    monkeypatch.setattr(cc, "_cpu_identity", lambda: "model name=other cpu|flags=sse2")
    b = cc.cache_dir(tmp_path)
    assert b.parent == tmp_path and b != a  # another CPU never reads this CPU's entries
    monkeypatch.setenv("WBQP_JAX_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert cc.cache_dir().parent == tmp_path / "elsewhere"


def test_cache_folder_depends_on_jaxlib_build(tmp_path, monkeypatch):
    a = cc.cache_dir(tmp_path)
    monkeypatch.setattr(cc, "_jaxlib_identity", lambda: "0.0.0|_jax.so:1:2")
    assert cc.cache_dir(tmp_path) != a


def test_cache_can_be_turned_off(monkeypatch):
    monkeypatch.setenv("WBQP_JAX_CACHE", "0")
    assert cc.enable_compilation_cache() is None
