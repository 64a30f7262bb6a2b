import math

import torch

from engine.generation.diffusion import Schedule


def test_cosine_schedule_runs_from_clean_to_noise():
    s = Schedule.cosine()
    ab = s.alphas_cumprod
    assert s.n_steps == 1000
    assert ab[0] > 0.999 and ab[-1] < 1e-4
    assert bool((ab[1:] < ab[:-1]).all())


def test_ddim_with_eta_one_and_unit_stride_is_the_ddpm_posterior():
    s = Schedule.cosine()
    torch.manual_seed(0)
    x_t, x0 = torch.randn(2, 5, 3), torch.randn(2, 5, 3)
    t = 500
    ab_t, ab_prev = float(s.alphas_cumprod[t]), float(s.alphas_cumprod[t - 1])
    beta = 1 - ab_t / ab_prev
    mean = (math.sqrt(ab_prev) * beta / (1 - ab_t)) * x0 + (math.sqrt(1 - beta) * (1 - ab_prev) / (1 - ab_t)) * x_t
    var = beta * (1 - ab_prev) / (1 - ab_t)
    noise = torch.randn_like(x_t)
    got = s.step(x_t, x0, t, t - 1, 1.0, lambda: noise)
    assert torch.allclose(got, mean + math.sqrt(var) * noise, atol=1e-5)


def test_respaced_timesteps_cover_both_ends():
    s = Schedule.cosine()
    steps = s.timesteps(20)
    assert steps[0] == 999 and steps[-1] == 0 and len(steps) == 20
    assert steps == sorted(steps, reverse=True)
    assert s.timesteps(None) == list(range(999, -1, -1))


def test_q_sample_matches_the_forward_formula():
    s = Schedule.cosine()
    x0, eps = torch.ones(3, 4, 2), torch.full((3, 4, 2), 2.0)
    t = torch.tensor([0, 400, 999])
    out = s.q_sample(x0, t, eps)
    for i in range(3):
        ab = float(s.alphas_cumprod[t[i]])
        assert torch.allclose(out[i], torch.full((4, 2), math.sqrt(ab) + 2 * math.sqrt(1 - ab)), atol=1e-6)
