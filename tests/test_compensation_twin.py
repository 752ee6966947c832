"""Done-when check on the simulated twin (measured, not predicted): table tracking and its accelerometer.

The full check (all channels, nominal and varied twins) is
``python -m rths_design.compensation.twin_check``; this test runs the table
configuration with shorter records to stay fast.
"""

import pytest

pytest.importorskip("rths_runtime.twin.card")

from rths_design.compensation import twin_check  # noqa: E402


@pytest.mark.slow
@pytest.mark.parametrize("variation, seed", [(0.0, 0), (0.1, 3)])
def test_table_channels_meet_tolerances_on_the_twin(variation, seed):
    res = twin_check.check_twin(variation=variation, seed=seed, duration=20.0,
                                channels=["table_pos", "table_acc"])
    for ch, r in res.items():
        c, u = r["compensated"], r["uncompensated"]
        assert r["min_coherence"] > 0.95, ch
        assert c["gain_db"] <= 0.5 and c["phase_deg"] <= 3.0 and abs(c["delay_ms"]) < 0.5, (ch, c)
        # compensation is what made the difference: the raw path misses the phase tolerance
        assert u["phase_deg"] > 3.0, (ch, u)
        assert r["hf_gain_db"] <= 12.0 + 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("variation, seed", [(0.0, 0), (0.1, 3)])
def test_cart_channel_meets_tolerances_with_the_identified_drive(variation, seed):
    # measured: 0.12 dB / 1.2 deg / -0.00 ms nominal, 0.11 dB / 1.1 deg varied (the PD loop alone, without the
    # drive feed-forward, left 1.86 dB / 8.9 deg after compensation)
    res = twin_check.check_twin(variation=variation, seed=seed, duration=20.0, channels=["cart1_pos"])
    r = res["cart1_pos"]
    c = r["compensated"]
    assert r["min_coherence"] > 0.95
    assert c["gain_db"] <= 0.5 and c["phase_deg"] <= 3.0 and abs(c["delay_ms"]) < 0.5, c
    assert r["hf_gain_db"] <= 12.0 + 1e-6
    # the drive identification recovers the twin's drive (its own ground truth) closely enough to feed forward
    from rths_runtime.twin.card import TwinCard

    p = TwinCard(config="bottom", fs=1000.0, seed=seed, variation=variation).params
    drive = r["cart_drive"]
    assert drive["force_per_volt"] == pytest.approx(p.cart_force_per_volt, rel=0.03)
    assert drive["damping"] == pytest.approx(p.cart_viscous + p.cart_force_per_volt * p.cart_emf_per_speed, rel=0.03)
    assert drive["coulomb"] == pytest.approx(p.cart_coulomb, rel=0.1)
