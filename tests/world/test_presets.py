import pytest

import jaxforce as jf
from jaxforce.world.plant import Plant


def test_stage_travel_default_and_checks():
    w = jf.world()
    assert w.plant.travel == (-0.01, 0.01)
    jf.check_start(w, 0.0)
    jf.check_start(w, -0.01)
    with pytest.raises(jf.ParameterError, match=r"x0 = 5 m is outside the stage travel \[-0.01, 0.01\] m"):
        jf.check_start(w, 5.0)
    with pytest.raises(jf.ParameterError, match="not finite"):
        jf.check_start(w, float("nan"))
    with pytest.raises(jf.ParameterError, match=r"Plant.travel\[1\]"):
        Plant(travel=(-0.01, 0.0))
    with pytest.raises(jf.ParameterError, match="pair"):
        Plant(travel=(0.01,))
