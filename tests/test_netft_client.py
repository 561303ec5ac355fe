"""A third-party NetFT client (pynetft, from the package index) against the twin's box, with its defaults: it reads
the calibration from the box's configuration page (netftapi2.xml) as it does from a real box, then streams RDT."""
import time

import numpy as np
import pytest

pytest.importorskip("mujoco")
pynetft = pytest.importorskip("pynetft")

from ecs_runtime.bus import open_bus  # noqa: E402
from ecs_runtime.config import EcsConfig, load_config  # noqa: E402
from ecs_twin.process import SimProcess  # noqa: E402


@pytest.fixture()
def sim():
    cfg = load_config(EcsConfig, None, ["lcm.url=memq://", "sim.camera.rate_hz=1"])
    process = SimProcess(cfg, open_bus("memq://"), netft_port=0)  # any free ports on 127.0.0.1
    yield process
    process.close()


def stream(sim, sim_duration_s: float, settle_s: float = 0.0):
    """pynetft with its defaults against the twin's box while the twin runs paced. -> (samples after settle_s of
    twin time, {rdt_sequence: (the reading the box encoded, the twin's true wrench + the sensor's bias)}, wall s of
    the samples' window)."""
    sent = {}
    bias = np.concatenate([sim.cfg.ft.force_bias_n, sim.cfg.ft.torque_bias_nm])
    publish = sim.netft.publish

    def spy(wrench):
        publish(wrench)
        if sim.netft.streaming:
            sent[sim.netft.rdt_sequence % 2**32] = (np.array(wrench), sim.twin.true_wrench() + bias)

    sim.netft.publish = spy
    samples = []
    config = pynetft.Config(sensor_host="127.0.0.1", rdt_port=sim.netft.port, http_port=sim.netft.http_port)
    with pynetft.Client(config, callback=samples.append):
        if settle_s:
            sim.run(sim_duration_s=settle_s, paced=True)
        first, t0 = len(samples), time.monotonic()
        sim.run(sim_duration_s=sim_duration_s, paced=True)
        wall_s = time.monotonic() - t0
    return samples[first:], sent, wall_s


def test_pynetft_reads_the_boxs_calibration_and_streams_the_twins_forces(sim):
    samples, sent, _ = stream(sim, 1.0)
    assert len(samples) > 100, f"{len(samples)} samples"
    first = samples[0]
    assert (first.force_unit, first.torque_unit) == (pynetft.ForceUnit.NEWTON, pynetft.TorqueUnit.NEWTON_METER)
    matched = [(s, sent[s.rdt_sequence]) for s in samples if s.rdt_sequence in sent]
    assert len(matched) == len(samples), "every sample is a record the box sent"
    cpf, cpt = sim.cfg.ft.counts_per_force, sim.cfg.ft.counts_per_torque
    noise = np.array([sim.cfg.ft.force_noise_n] * 3 + [sim.cfg.ft.torque_noise_nm] * 3)
    for sample, (reading, truth) in matched:
        wrench = np.array(sample.wrench)
        # The reading, to half a count: no calibration was passed by hand, so the scale is the page's.
        assert np.all(np.abs(wrench - reading) <= np.array([1 / cpf] * 3 + [1 / cpt] * 3) * 0.5 + 1e-12)
        assert np.all(np.abs(wrench - truth) < 6 * noise + 1e-9)  # the twin's true wrench, within the noise
