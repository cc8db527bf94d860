"""Context prediction: the EDL loss and uncertainty on a toy problem, the confidence rule, the mode filter."""

import numpy as np
import pytest
import torch
from torch import nn

from appl.learners.context import ScanAugment, edl_loss, kl_dirichlet_uniform, scan_augment, train_classifier
from appl.policies.context import (
    ConvScanNet,
    ModeFilter,
    Standardize,
    appld_features,
    appld_mlp,
    appli_features,
    confident_context,
    edl_outputs,
    path_bearing_ok,
)


def test_kl_of_uniform_dirichlet_is_zero_and_loss_is_finite():
    a = torch.ones(3, 4)
    assert torch.allclose(kl_dirichlet_uniform(a), torch.zeros(3), atol=1e-6)
    logits = torch.randn(5, 3)
    y = torch.tensor([0, 1, 2, 0, 1])
    assert torch.isfinite(edl_loss(logits, y, epoch=3))


def test_edl_is_confident_on_training_contexts_and_unsure_away_from_them():
    """EDL's uncertainty u = K / S measures missing evidence. With Sensoy's weight decay (0.005), points between
    and beside the two training contexts get too little evidence to pass epsilon_u = 0.8 and fall back to the
    default context. (A ReLU network still extrapolates evidence far out along the data's own direction.)"""
    rng = np.random.default_rng(0)
    x = np.vstack([rng.normal((-2, 0), 0.3, (200, 2)), rng.normal((2, 0), 0.3, (200, 2))]).astype(np.float32)
    y = np.array([0] * 200 + [1] * 200)
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(2, 16), nn.ReLU(), nn.Linear(16, 2))
    stats = train_classifier(net, x, y, evidential=True, epochs=60, lr=1e-2, batch=32, weight_decay=0.005)
    assert stats["val_acc"] > 0.97
    with torch.no_grad():
        conf_train = edl_outputs(net(torch.tensor([[-2.0, 0.0], [2.0, 0.0]])))["confidence"]
        conf_away = edl_outputs(net(torch.tensor([[0.0, 0.0], [0.0, 3.0], [0.0, -3.0], [0.0, 8.0]])))["confidence"]
        ctx = confident_context(net(torch.tensor([[-2.0, 0.0], [0.0, 3.0], [2.0, 0.0]])), epsilon_u=0.8)
    assert conf_train.min() > 0.8 and conf_away.max() < 0.8
    assert list(ctx) == [1, 0, 2]  # unsure -> the default context 0


def test_training_goes_on_until_each_context_is_confident_on_its_own_samples():
    """APPLI's until_confident rule: after the fixed epochs, train on while a context has too few of its training
    samples at confidence >= epsilon_u (Eq. 6 would never apply it there), and stop once all have enough."""
    rng = np.random.default_rng(0)
    x = np.vstack([rng.normal((-2, 0), 0.3, (200, 2)), rng.normal((2, 0), 0.3, (200, 2))]).astype(np.float32)
    y = np.array([0] * 200 + [1] * 200)
    runs = {}
    for name, kw in (("fixed", {}), ("until", {"until_confident": 0.95, "max_epochs": 400, "check_every": 2}),
                     ("capped", {"until_confident": 0.95, "max_epochs": 6})):
        torch.manual_seed(0)
        net = nn.Sequential(nn.Linear(2, 16), nn.ReLU(), nn.Linear(16, 2))
        runs[name] = train_classifier(net, x, y, evidential=True, epochs=2, lr=1e-3, batch=32, annealing_epochs=0,
                                      **kw)
    assert runs["fixed"]["epochs"] == 2 and max(runs["fixed"]["confident_share"].values()) < 0.5
    assert 2 < runs["until"]["epochs"] < 400 and min(runs["until"]["confident_share"].values()) >= 0.95
    assert runs["capped"]["epochs"] == 6  # never past max_epochs
    with pytest.raises(ValueError, match="evidential"):
        train_classifier(nn.Linear(2, 2), x, y, evidential=False, epochs=1, until_confident=0.9)


def test_no_context_samples_teach_the_edl_classifier_where_to_be_unsure():
    """A label of -1 (APPLI's observed stretches: the default context) has no data term in the EDL loss, only the
    KL term, which pulls its evidence to zero: where such samples lie the classifier is unsure."""
    logits = torch.randn(6, 3)
    y = torch.tensor([-1, -1, 0, 1, 2, -1])
    alpha = nn.functional.softplus(logits[y < 0]) + 1.0
    assert torch.allclose(edl_loss(logits[y < 0], y[y < 0], epoch=0, annealing_epochs=0),
                          kl_dirichlet_uniform(alpha).mean(), atol=1e-5)
    rng = np.random.default_rng(0)
    x = np.vstack([rng.normal((-2, 0), 0.3, (200, 2)), rng.normal((2, 0), 0.3, (200, 2)),
                   rng.normal((0, 3), 0.5, (200, 2))]).astype(np.float32)
    labels = np.array([0] * 200 + [1] * 200 + [-1] * 200)
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(2, 16), nn.ReLU(), nn.Linear(16, 2))
    stats = train_classifier(net, x, labels, evidential=True, epochs=60, lr=1e-2, batch=32, annealing_epochs=0)
    assert stats["val_acc"] > 0.97 and stats["none_confidence"] < 0.2
    with torch.no_grad():
        ctx = confident_context(net(torch.tensor([[-2.0, 0.0], [0.0, 3.0], [2.0, 0.0]])), epsilon_u=0.8)
    assert list(ctx) == [1, 0, 2]
    with pytest.raises(ValueError, match="evidential"):
        train_classifier(nn.Linear(2, 2), x, labels, evidential=False, epochs=1)


def test_mode_filter():
    f = ModeFilter(3)
    assert [f(c) for c in [1, 1, 2, 1, 2, 2, 2]] == [1, 1, 1, 1, 2, 2, 2]


def test_scan_features():
    scan = np.full(720, np.inf)
    scan[300:420] = 1.0
    a = appld_features(scan)
    assert a.shape == (718,) and a.max() == 30.0 and a.min() == 1.0
    b = appli_features(scan)
    assert b.shape == (640,) and np.isclose(b.max(), 0.2) and b.min() >= 0.0


def test_scan_augment_shifts_mirrors_and_keeps_the_centre_crop_for_evaluation():
    full = np.tile(np.linspace(0.0, 1.0, 720, dtype=np.float32), (64, 1))
    aug = ScanAugment(640, max_shift=27, mirror=True, noise=0.01)
    out = aug(full, np.random.default_rng(0))
    assert out.shape == (64, 640) and out.min() >= 0.0 and out.max() <= 1.0
    starts = np.round(np.minimum(out[:, 0], out[:, -1]) * 719)  # first beam index of each crop
    assert starts.min() >= 40 - 27 - 8 and starts.max() <= 40 + 27 + 8 and len(np.unique(starts)) > 5
    assert (out[:, 0] > out[:, -1]).any() and (out[:, 0] < out[:, -1]).any()  # some mirrored, some not
    assert np.array_equal(aug.eval_view(full), full[:, 40:680])


def test_path_bearing_rule_sends_sharp_turns_to_the_default_context():
    ahead = np.stack([0.2 * np.arange(1, 11), np.zeros(10)], axis=1)
    assert path_bearing_ok(ahead) and path_bearing_ok(None)
    assert not path_bearing_ok(ahead[:, ::-1])  # the path leaves at 90 degrees
    behind = -ahead
    assert not path_bearing_ok(behind)


def test_appli_policy_falls_back_to_default_when_the_path_turns_away():
    from appl.nav.params import APPL_SPACE
    from appl.policies.base import MetaObservation
    from appl.policies.library import ParameterLibraryPolicy

    torch.manual_seed(0)
    net = ConvScanNet(640, 1)
    with torch.no_grad():
        net.head.bias.fill_(50.0)  # overwhelming evidence for context 1 on any scan
    theta1 = APPL_SPACE.validate({"max_vel_x": 1.5}, "raise")
    pol = ParameterLibraryPolicy("appli", {1: theta1}, net, APPL_SPACE, window=1, path_check=True)
    scan = np.full(720, 2.0)
    straight = np.stack([0.2 * np.arange(1, 11), np.zeros(10)], axis=1)
    obs = MetaObservation(0.0, scan, np.zeros(720), np.zeros(3), np.zeros(2), np.zeros(2), 0.0,
                          APPL_SPACE.default, straight)
    assert np.array_equal(pol(obs), theta1)
    obs.plan_ahead = straight[:, ::-1]
    assert np.array_equal(pol(obs), APPL_SPACE.default)


def test_narrow_scans_and_bad_splits_are_refused():
    import pytest

    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="fewer than the 640-beam crop"):
        scan_augment(np.zeros((4, 600), np.float32), rng)
    # a scan barely wider than the crop: shifts shrink to what it leaves, never wrap around
    out = scan_augment(np.tile(np.arange(650, dtype=np.float32) / 650, (50, 1)), rng, max_shift=27)
    assert out.shape == (50, 640) and out[:, 0].min() >= 0.0 and out[:, 0].max() <= 10 / 650 + 1e-6
    net = nn.Sequential(nn.Linear(2, 2))
    with pytest.raises(ValueError, match="val_frac"):
        train_classifier(net, np.zeros((10, 2), np.float32), np.zeros(10, int), False, epochs=1, val_frac=1.0)


def test_standardize_fits_each_beam_and_leaves_constant_beams_alone():
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.uniform(0.1, 30.0, 200), np.full(200, 30.0), rng.normal(2.0, 0.5, 200)])
    out = Standardize(3).fit(x)(torch.as_tensor(x, dtype=torch.float32)).numpy()
    assert np.allclose(out[:, [0, 2]].mean(axis=0), 0.0, atol=1e-4)
    assert np.allclose(out[:, [0, 2]].std(axis=0), 1.0, atol=1e-3)
    assert np.allclose(out[:, 1], 0.0)  # a beam that never changes: centred, not divided by ~0
    net = appld_mlp(3, 2, standardize=True)
    assert isinstance(net[0], Standardize) and set(net.state_dict()) >= {"0.mean", "0.scale"}
    assert not isinstance(appld_mlp(3, 2)[0], Standardize)


def test_translated_scan_matches_a_scan_taken_from_the_moved_sensor():
    from appl.learners.context import translate_scans
    from appl.robot.geometry import Geometry
    from appl.robot.laser import Laser, LaserConfig
    from appl.world.world import Pose2D, World

    world = World("t", circles=[[2.0, 0.4, 0.3], [1.0, -1.5, 0.25]], segments=[[-1.0, 2.5, 6.0, 2.5],
                  [-1.0, -2.5, 6.0, -2.5], [4.0, -2.5, 4.0, 2.5]], start=Pose2D(0, 0, 0), goal=(3, 0))
    cfg = LaserConfig(noise_std=0.0, offset_x=0.0)
    laser = Laser(cfg, Geometry(world), np.random.default_rng(0))
    here = laser.scan(0.0, 0.0, 0.0)
    assert np.allclose(translate_scans(here[None], np.zeros((1, 2)))[0], here, rtol=0, atol=1e-9)  # no shift
    for shift in ((0.1, 0.0), (-0.07, 0.1), (0.0, -0.1)):
        moved = translate_scans(here[None], np.array([shift]))[0]
        truth = laser.scan(*shift, 0.0)
        both = np.isfinite(moved) & np.isfinite(truth)
        assert both.mean() > 0.8  # a few beams look where the old position could not see: no return there
        err = np.abs(moved[both] - truth[both])
        assert np.median(err) < 0.01 and np.quantile(err, 0.95) < 0.05
        # and the augmentation is not a no-op: the moved sensor sees the front wall closer or farther
        ahead = int(np.argmin(np.abs(cfg.angles)))
        assert moved[ahead] == pytest.approx(truth[ahead], abs=0.02)
    with pytest.raises(ValueError, match="2 scans but 1 shifts"):
        translate_scans(np.ones((2, 720)), np.zeros((1, 2)))


def test_translation_views_are_drawn_per_sample_and_evaluation_sees_the_recording():
    views = np.stack([np.full((16, 720), v, dtype=np.float32) for v in (0.1, 0.5, 0.9)], axis=1)
    aug = ScanAugment(640, max_shift=0, mirror=False, noise=0.0)
    out = aug(views, np.random.default_rng(0))
    assert out.shape == (16, 640) and len(np.unique(out[:, 0])) > 1  # different views in one batch
    assert np.all(aug.eval_view(views) == np.float32(0.1))
