"""The simulated Yes/No observer: Eq. (11) for the CSF plane, the JND model's own pooling for the masking sphere."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from experiments.observers import SimulatedObserver, changed_pairs_patch, pooled_visibility
from jnd.mesh import Mesh
from jnd.perception import CSF, Masking, PerceptualModel
from jnd.profiler import Profiler
from stimuli import geometry as geo
from stimuli.csf import csf_stimulus
from stimuli.lab import paper_mask_contrasts
from stimuli.masking import masking_stimulus

PAPER = PerceptualModel()
OTHER = PerceptualModel(csf=CSF(a=-15.13, f0=0.0105, p=0.53), masking=Masking(k1=0.006, k2=88.29, s=1.0, b=3.0))


def _full_mesh_visibility(s, model):
    profiler = Profiler(s.reference, display=s.display, camera=s.camera, model=model)
    d = np.zeros((s.reference.n_vertices, 3))
    d[s.vertex] = s.test.vertices[s.vertex] - s.reference.vertices[s.vertex]
    return float(profiler.visibility(d, light=s.light)[s.vertex])


def test_the_changed_pairs_patch_gives_the_whole_meshs_visibility():
    for mask, dc in ((0.0127, 0.01), (0.045, 0.03), (0.0847, 0.08)):
        s = masking_stimulus(mask, dc)
        patch, k = changed_pairs_patch(s.reference, s.vertex)
        # The 6 faces around the vertex and the 6 across its 1-ring edges.
        assert patch.n_faces == 12 and np.array_equal(patch.vertices[k], s.reference.vertices[s.vertex])
        assert pooled_visibility(s, PAPER) == _full_mesh_visibility(s, PAPER)


@pytest.mark.parametrize("model", [PAPER, OTHER], ids=["paper", "other"])
def test_on_the_masking_stimulus_the_pooling_is_the_target_pairs_eq11(model):
    """The target pair dominates (stimuli.masking), so the model's pooled visibility is Eq. (11) of the target
    pair: T = Eq. (8) at its mask contrast and frequency.  Over the paper's masks and 0.25-4 x threshold."""
    obs = SimulatedObserver(model, false_alarm_rate=0.03, lapse_rate=0.01)
    for mask in paper_mask_contrasts():
        t = float(model.threshold(mask, 2.0))
        for ratio in (0.25, 1.0, 4.0):
            s = masking_stimulus(mask, ratio * t)
            target = 1 - math.exp(-((s.delta_contrast / obs.threshold(mask_contrast=s.mask_contrast,
                                                                      frequency_cpd=s.frequency_cpd)) ** model.psychometric.beta))
            assert obs.visibility(s) == pytest.approx(target, rel=1e-12)
            assert obs.p_yes_to(s) == pytest.approx(obs.p_yes(s.delta_contrast, mask_contrast=s.mask_contrast,
                                                              frequency_cpd=s.frequency_cpd), rel=1e-12)


def test_the_pooling_takes_the_most_visible_pair_when_the_target_does_not_dominate():
    """Move a vertex of the target pair along its normal instead (the previous design): other pairs then change
    more than the target, and the pooled visibility is the largest Eq. (11) over the 12 changed pairs, computed
    here independently from Eqs. (2), (8) and (11) (no pair changes convexity or starts in shadow here)."""
    s = masking_stimulus(0.0127, 0.0)
    normal = geo.vertex_normals(s.reference.vertices, s.reference.faces)[s.vertex]
    moved = s.reference.vertices.copy()
    moved[s.vertex] += 0.05 * normal
    s2 = dataclasses.replace(s, test=Mesh(moved, s.reference.faces, "moved along the normal"))
    pairs, _ = geo.face_pairs(s.reference.faces)
    around = pairs[geo.pairs_of_vertex(pairs, s.vertex)]
    c0 = geo.pair_contrasts(s.reference.vertices, around, s.light)
    c1 = geo.pair_contrasts(moved, around, s.light)
    na, nb = geo.pair_normals(s.reference.vertices, around)
    assert np.all(na @ s.light > 0) and np.all(nb @ s.light > 0)  # every pair counts (both faces lit)
    f0 = geo.pair_frequencies_cpd(s.reference.vertices, around, s.camera, s.display)
    f1 = geo.pair_frequencies_cpd(moved, around, s.camera, s.display)
    sens = np.maximum(PAPER.csf(f0), PAPER.csf(f1))  # the more sensitive of the two frequencies (jnd.kernel)
    t = PAPER.masking(c0 * sens) / sens
    x = np.abs(c1 - c0) / t
    target = np.all(around == s.pair, axis=1)
    assert x.max() > 1.05 * x[target][0]  # a neighbour dominates here
    assert pooled_visibility(s2, PAPER) == pytest.approx(1 - math.exp(-(x.max() ** 3.6)), rel=1e-9)


def test_csf_trials_are_eq11_of_the_displaced_pair_as_before():
    obs = SimulatedObserver(false_alarm_rate=0.03, lapse_rate=0.01)
    s = csf_stimulus(4.0, 0.02)
    t = 1.0 / float(PAPER.csf(s.frequency_cpd))
    assert obs.p_yes_to(s) == pytest.approx(0.03 + 0.96 * (1 - math.exp(-((s.contrast / t) ** 3.6))), rel=1e-12)
    assert obs.p_yes_to(s) == obs.p_yes(s.contrast, mask_contrast=0.0, frequency_cpd=s.frequency_cpd)


def test_respond_to_draws_one_uniform_against_p_yes():
    obs = SimulatedObserver(false_alarm_rate=0.03, lapse_rate=0.01)
    s = masking_stimulus(0.03, 0.025)
    p = obs.p_yes_to(s)
    for seed in range(20):
        rng, twin = np.random.default_rng(seed), np.random.default_rng(seed)
        assert obs.respond_to(s, rng=rng) == (twin.random() < p)
        assert rng.random() == twin.random()  # exactly one draw was used
    for stimulus in (s, csf_stimulus(4.0, 0.02)):  # answer_to: the same draw, and the p it was drawn with
        p = obs.p_yes_to(stimulus)
        for seed in range(20):
            rng, twin = np.random.default_rng(seed), np.random.default_rng(seed)
            assert obs.answer_to(stimulus, rng=rng) == (twin.random() < p, p)
            assert rng.random() == twin.random()
    with pytest.raises(TypeError, match="rng="):
        obs.respond_to(s, rng=0)
