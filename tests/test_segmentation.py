import numpy as np

from mocap_core.fillers.body_space import complete_body_poses
from mocap_core.kernels.segmentation import ppca_segment


def test_cut_found_where_two_real_behaviours_meet(sample_takes):
    """A basketball take followed by a different subject's take: one cut near the seam."""
    first = complete_body_poses(sample_takes["cmu_dribble_shoot_basketball.c3d"])[0]
    second = complete_body_poses(sample_takes["85_02.c3d"])[0]
    segments = ppca_segment(np.concatenate([first, second]))
    cuts = [start for start, _ in segments[1:]]
    assert any(abs(c - len(first)) <= 160 for c in cuts), (cuts, len(first))
    assert segments[0][0] == 0 and segments[-1][1] == len(first) + len(second)
    assert all(a < b for a, b in segments)
