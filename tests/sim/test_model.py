"""The XML contract as `load_model` checks it, and the native stability pre-flight."""

import pytest

from robomorph.shared.errors import SimulationError
from robomorph.shared.sim.model import check_stability, load_model
from tests.sim.designs import design_xml

MINIMAL = """<mujoco><option timestep="0.005"/><worldbody>
  <geom name="terrain_floor" type="plane" size="0 0 .1" contype="0" conaffinity="1"/>
  <body name="link0" pos="0 0 0.1"><freejoint name="root"/>
    <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.045" contype="1" conaffinity="0"/>
    {site}
    <body name="link1" pos="0.15 0 0"><joint name="joint1" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.045" contype="1" conaffinity="0"/>
    </body>
  </body></worldbody>
  <actuator><motor name="act1" joint="joint1" gear="{gear}" ctrlrange="-1 1"/></actuator>
</mujoco>"""


def minimal(site='<site name="head" pos="0.075 0 0"/>', gear="1") -> str:
    return MINIMAL.format(site=site, gear=gear)


def test_reference_design_follows_the_contract():
    m = load_model(design_xml("flat", "flat", self_collisions=False))
    assert m.nu == m.n_hinges > 0
    assert m.head_z0 > 0
    assert m.up_local.shape == (3,)


def test_minimal_model_loads():
    m = load_model(minimal())
    assert (m.nu, m.n_hinges) == (1, 1)
    assert m.head_z0 == pytest.approx(0.1)


@pytest.mark.parametrize(
    ("xml", "code"),
    [
        ("<mujoco><worldbody><body>", "model_rejected"),
        (minimal(site=""), "contract_violation"),
        (minimal().replace('ctrlrange="-1 1"', 'ctrlrange="-2 2"'), "contract_violation"),
        (minimal().replace('<freejoint name="root"/>', ""), "contract_violation"),
    ],
)
def test_contract_violations_have_stable_codes(xml, code):
    with pytest.raises(SimulationError) as e:
        load_model(xml)
    assert e.value.code == code


def test_preflight_catches_a_diverging_model():
    exploding = minimal(gear="1e9").replace('timestep="0.005"', 'timestep="0.05"')
    with pytest.raises(SimulationError) as e:
        check_stability(load_model(exploding))
    assert e.value.code == "nan_state"
    check_stability(load_model(minimal()))  # a sane model passes
