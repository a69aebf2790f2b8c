"""The shipped differential-drive model (§5.5): loads for its closed loop only and meets its card on fresh data."""

import numpy as np
import pytest

from flightsamp.control.dfl import DFLGains
from flightsamp.layout import DIFF_DRIVE_DESIRED
from flightsamp.learning.backend import SHIPPED_DD_CARD, SHIPPED_DD_CHECKPOINT, SHIPPED_DD_MODEL, LearnedTubeBackend, ModelMismatchError, file_sha256
from flightsamp.learning.card import load_card
from flightsamp.learning.dataset import DatasetConfig, generate_split
from flightsamp.systems.diff_drive import diff_drive_dfl
from flightsamp.systems.quadrotor import quadrotor_lee
from flightsamp.trajectory import DesiredTrajectory


@pytest.fixture(scope="module")
def dd():
    return LearnedTubeBackend.load(SHIPPED_DD_MODEL, closed_loop=diff_drive_dfl(integrator="euler"), dt_s=0.05)


def test_card_describes_the_file_and_the_closed_loop(dd):
    card = load_card(SHIPPED_DD_CARD)
    assert card["model"]["sha256"] == file_sha256(SHIPPED_DD_CHECKPOINT) and card["model"]["bytes"] <= 5 * 2**20
    assert card["weights"]["sha256"] == file_sha256(SHIPPED_DD_MODEL) and card["weights"]["converted_from"] == SHIPPED_DD_CHECKPOINT.name
    assert card["valid_for"]["closed_loop"]["system"] == dd.checkpoint.signature["system"] == diff_drive_dfl().system.spec.name
    assert card["data"]["config"]["system"] == "diff_drive" and card["data"]["config"]["v_magn_test"] == 1.1
    assert dd.model.n_in == 2 and dd.model.n_out == 6  # [v_d] in; r_q (2), r_u (2), u (2) out


def test_meets_its_card_on_a_fresh_test_set(dd):
    ds = generate_split(DatasetConfig(system="diff_drive"), "test", 30, seed=2025)  # v_magn 1.1, a seed the card did not use
    m = dd.evaluate(ds)
    ref = load_card(SHIPPED_DD_CARD)["metrics"]["test"]
    assert m["mae_rq_m"] <= 1.5 * ref["mae_rq_m"] and m["mae_u"] <= 1.5 * ref["mae_u"] and m["mae_ru"] <= 1.5 * ref["mae_ru"], (m, ref)
    # well below the spread of the exact radii: the network follows the tubes, not their mean
    nq = np.linalg.norm(ds.r_q, axis=-1)
    assert m["mae_rq_m"] < 0.5 * np.mean(np.abs(nq - nq.mean()))  # the shipped model on this seed: 0.32
    # radii are non-negative and the hidden state chains like one pass
    d = ds.desired[0].astype(np.float64)
    whole = dd.predict(DesiredTrajectory(d, 0.05, DIFF_DRIVE_DESIRED))
    a = dd.predict(DesiredTrajectory(d[:90], 0.05, DIFF_DRIVE_DESIRED))
    b = dd.predict(DesiredTrajectory(d[90:], 0.05, DIFF_DRIVE_DESIRED), a.final)
    np.testing.assert_allclose(np.concatenate([a.r_q, b.r_q]), whole.r_q, rtol=1e-4, atol=1e-7)
    assert np.all(whole.r_q >= 0) and np.all(whole.r_u >= 0)


def test_refuses_the_quadrotor_and_other_gains(dd):
    with pytest.raises(ModelMismatchError, match="only valid for what it was trained on"):
        LearnedTubeBackend.load(SHIPPED_DD_MODEL, closed_loop=quadrotor_lee(integrator="euler"))
    with pytest.raises(ModelMismatchError, match="k_p"):
        LearnedTubeBackend.load(SHIPPED_DD_MODEL, closed_loop=diff_drive_dfl(gains=DFLGains(k_p=3.0), integrator="euler"))
