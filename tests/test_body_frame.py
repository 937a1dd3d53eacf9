import numpy as np

from mocap_core import CMU41
from mocap_core.kernels.body_frame import direct_frames, estimate_frames, to_body, to_world


def test_body_frame_definition_and_exact_inverse(sample_takes):
    take = sample_takes["02_05.c3d"]
    frames = direct_frames(take.positions, CMU41)
    assert frames.known.all()
    body = to_body(take.positions, frames)
    np.testing.assert_allclose(body[:, CMU41.index("C7")], 0.0, atol=1e-9)
    across = body[:, CMU41.index("RSHO")] - body[:, CMU41.index("LSHO")]
    np.testing.assert_allclose(across[:, 1], 0.0, atol=1e-9)  # shoulders along x
    assert (across[:, 0] > 0).all()
    np.testing.assert_allclose(to_world(body, frames), take.positions, rtol=0, atol=1e-9)


def test_frame_found_from_torso_when_c7_and_a_shoulder_are_missing(liu_model_small, sample_takes):
    take = sample_takes["85_02.c3d"]
    truth = direct_frames(take.positions, CMU41)
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[:, [CMU41.index("C7"), CMU41.index("LSHO")]] = True
    gapped = take.with_missing(removed)
    assert not direct_frames(gapped.positions, CMU41).known.any()
    found = estimate_frames(
        gapped.positions, CMU41, liu_model_small.body_space_.template_index, liu_model_small.body_space_.template
    )
    assert found.known.all()
    heading_error = np.degrees(np.abs(np.angle(np.exp(1j * (found.heading - truth.heading)))))
    origin_error = np.linalg.norm(found.origin - truth.origin, axis=1)
    assert np.median(heading_error) < 10.0
    assert np.median(origin_error) < 60.0
