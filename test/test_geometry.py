"""The shared geometry: one description, consistent forward/inverse maps, clear config errors."""
import numpy as np
import pytest
import yaml

from pam_pogo_core.config import config_dir
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import (N_CYL, cylinder_lengths, load_geometry, pam_lengths,
                                    pelvis_rotation)


@pytest.fixture(scope='module')
def geom():
    return load_geometry()


def test_neutral_pose_is_mid_stroke(geom):
    lengths = pam_lengths(geom, np.zeros(5))
    mid = geom.pam_cylinder.min_length_m + 0.5 * geom.pam_cylinder.stroke_m
    assert np.all(np.abs(lengths - mid) < 0.01)


def test_tilt_is_invisible_to_the_cylinders(geom):
    pose = np.array([0.03, -0.02, 0.01, 0.2, -0.1])
    assert np.allclose(pam_lengths(geom, pose, tilt=0.3), pam_lengths(geom, pose), atol=1e-12)


def test_rotation_order_rz_rx_ry():
    r = pelvis_rotation(0.3, 0.2, 0.1)
    assert np.allclose(r @ r.T, np.eye(3))
    # obliquity: the medio-lateral axis leaves the horizontal plane by phi
    ml = pelvis_rotation(0.4, 0.2) @ np.array([0.0, 1.0, 0.0])
    assert np.isclose(np.arcsin(ml[2]), 0.2)
    assert np.isclose(np.arctan2(-ml[0], ml[1]), 0.4)


@pytest.mark.parametrize('which', ['hip_cylinder', 'knee_cylinder'])
def test_planar_cylinder_inverse(geom, which):
    cyl = getattr(geom, which)
    q = np.linspace(cyl.q_range[0], cyl.q_range[1], 50)
    assert np.allclose(cyl.angle(cyl.length(q)), q, atol=1e-9)
    eps = 1e-7
    fd = (cyl.length(q + eps) - cyl.length(q - eps)) / (2 * eps)
    assert np.allclose(cyl.dlength_dq(q), fd, atol=1e-6)


def test_cylinder_lengths_orders_pam_then_pogo(geom):
    task = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.2, 0.45, -0.1, 0.47])
    lengths = cylinder_lengths(geom, task)
    assert lengths.shape == (N_CYL,)
    assert lengths[7] == 0.45 and lengths[9] == 0.47
    assert np.isclose(lengths[6], geom.hip_cylinder.length(0.2))


def test_bad_geometry_file_names_the_key(tmp_path):
    data = yaml.safe_load((config_dir() / 'geometry.yaml').read_text())
    del data['pam']['cylinder']['bore_m']
    bad = tmp_path / 'geometry.yaml'
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match='bore_m'):
        load_geometry(bad)


def test_non_monotonic_cylinder_mount_is_refused(tmp_path):
    data = yaml.safe_load((config_dir() / 'geometry.yaml').read_text())
    data['pogo']['knee_cylinder_child_m'] = [0.05, -0.15]   # length folds over within the range
    bad = tmp_path / 'geometry.yaml'
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match='monotonic'):
        load_geometry(bad)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match='not found'):
        load_geometry(tmp_path / 'nope.yaml')
