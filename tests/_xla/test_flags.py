"""The XLA flags that entry points set (pure string handling; nothing here starts a backend)."""

import pytest

from jaxforce import xla_env as X


def test_fast_flags_add_the_wide_vector_preference_only_on_avx512(tmp_path, monkeypatch):
    with_avx512, without = tmp_path / "a", tmp_path / "b"
    with_avx512.write_text("processor : 0\nflags\t\t: fpu sse2 avx2 avx512f avx512dq\n")
    without.write_text("processor : 0\nflags\t\t: fpu sse2 avx2 fma\n")
    assert X.cpu_has_avx512(str(with_avx512)) and not X.cpu_has_avx512(str(without))
    assert not X.cpu_has_avx512(str(tmp_path / "missing"))
    monkeypatch.setattr(X, "cpu_has_avx512", lambda: True)
    assert X.xla_flags(base="").split() == [X.FAST_CPU_FLAGS, "--xla_cpu_prefer_vector_width=512"]
    monkeypatch.setattr(X, "cpu_has_avx512", lambda: False)
    assert X.xla_flags(base="").split() == [X.FAST_CPU_FLAGS]


def test_vector_width_kept_replaced_or_left_to_xla(monkeypatch):
    monkeypatch.setattr(X, "cpu_has_avx512", lambda: True)
    own = "--xla_cpu_prefer_vector_width=256"
    assert X.xla_flags(base=own).split() == [own, X.FAST_CPU_FLAGS]  # the user's width is kept
    assert X.xla_flags(base=own, vector_width=0).split() == [X.FAST_CPU_FLAGS]  # XLA's default
    assert X.xla_flags(base=own, vector_width=512).split() == [X.FAST_CPU_FLAGS, "--xla_cpu_prefer_vector_width=512"]
    assert X.xla_flags(fast=False, base="", n_devices=2).split() == ["--xla_force_host_platform_device_count=2"]
    assert X.preferred_vector_width(own + " --xla_foo=1") == "256" and X.preferred_vector_width("") is None
    with pytest.raises(ValueError, match="vector_width must be one of"):
        X.xla_flags(base="", vector_width=300)
