import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf
from jaxforce.reference import paper_duration


def test_paper_sinusoid():
    r = jf.sinusoid(0.5)
    t = jnp.array([0.0, 0.5, 1.0, 2.0])
    F, dF = jf.reference_at(r, t)
    np.testing.assert_allclose(F, [0.0, 0.1, 0.2, 0.0], atol=1e-12)
    assert paper_duration(0.2) == 10.0 and paper_duration(0.5) == 5.0 and paper_duration(1.0) == 5.0


@pytest.mark.parametrize("kind", ["sinusoid", "step", "ramp", "chirp"])
def test_derivative_matches_finite_difference(kind):
    ref = jf.Reference(kind=kind, peak=0.2, freq=0.3, freq_end=2.0, sweep=3.0, t0=0.5, rise=1.0, offset=0.01)
    t = jnp.linspace(0.05, 4.95, 97) + 1e-3  # away from the step/ramp corners
    F, dF = jf.reference_at(ref, t)
    h = 1e-6
    fd = (jf.reference_at(ref, t + h)[0] - jf.reference_at(ref, t - h)[0]) / (2 * h)
    corner = (np.abs(np.asarray(t) - 0.5) < 2e-3) | (np.abs(np.asarray(t) - 1.5) < 2e-3)
    np.testing.assert_allclose(np.asarray(dF)[~corner], np.asarray(fd)[~corner], atol=1e-6)
    assert np.all(np.asarray(F) >= 0.01 - 1e-12)


def test_bad_reference():
    with pytest.raises(jf.ParameterError, match="Reference.kind"):
        jf.Reference(kind="square")
    with pytest.raises(jf.ParameterError, match="Reference.freq"):
        jf.Reference(freq=-1.0)


def test_labels_name_the_kind_with_units():
    from jaxforce.reference import describe

    assert describe(jf.Reference(kind="step", peak=0.3, t0=1.0)) == "step 0.3 N at 1 s"
    assert describe(jf.sinusoid(0.2, offset=0.05)) == "sinusoid 0.2 Hz, 0.2 N peak, 0.05 N preload"
    assert "Hz" not in describe(jf.Reference(kind="ramp"))


def test_zero_reference_refused_unless_preloaded():
    from jaxforce.reference import check_nonzero

    for ref in (jf.sinusoid(0.0), jf.Reference(peak=0.0), jf.Reference(kind="step", t0=6.0)):
        with pytest.raises(jf.ParameterError, match="F_d = 0 N at every step"):
            check_nonzero(ref, 5.0)
    check_nonzero(jf.sinusoid(0.0, offset=0.1), 5.0)
    check_nonzero(jf.Reference(kind="step", t0=4.0), 5.0)


def test_zero_reference_message_names_the_cause():
    # the messages used to blame freq and quote a range that contained the value given
    from jaxforce.reference import check_nonzero

    with pytest.raises(jf.ParameterError, match="not a multiple of the sampling rate 1/Ts = 1000 Hz"):
        check_nonzero(jf.sinusoid(1000.0), 5.0)
    with pytest.raises(jf.ParameterError, match=r"duration = 0.001 s \(one control step"):
        check_nonzero(jf.sinusoid(0.5), 0.001)
    check_nonzero(jf.Reference(kind="step", t0=150.0), 200.0)  # decided after the first 100 s
    with pytest.raises(jf.ParameterError, match="Reference.t0 = 250 s"):
        check_nonzero(jf.Reference(kind="step", t0=250.0), 200.0)
