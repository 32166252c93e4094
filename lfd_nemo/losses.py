"""NEMO's losses (paper section III-B): variation, slowness and presence.

Every function takes network outputs of one minibatch and returns a scalar tensor; `nemo_losses`
returns them as a dict of named terms plus their weighted sum under ``"total"``, the one place
where terms are summed.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def variation_loss(z_a: torch.Tensor, z_b: torch.Tensor, beta: float = 10.0) -> torch.Tensor:
    """``E[exp(-beta * ||z_b - z_a||)]``: 1 when the two locations coincide, 0 far apart.

    Args:
        z_a: ``(B, 2)`` locations at times ``t``, normalised to ``[-1, 1]``.
        z_b: ``(B, 2)`` locations at times ``t + d``, ``d in [d_min, d_max]``.
        beta: How far apart (in z units) the locations must be to cost little.
    """
    return torch.exp(-beta * torch.linalg.vector_norm(z_b - z_a, dim=1)).mean()


def slowness_loss(z_a: torch.Tensor, z_b: torch.Tensor) -> torch.Tensor:
    """``E[||z_{t+1} - z_t||^2]`` over ``(B, 2)`` locations of consecutive frames."""
    return ((z_b - z_a) ** 2).sum(dim=1).mean()


def presence_loss(logits_pos: torch.Tensor, logits_neg: torch.Tensor) -> torch.Tensor:
    """``E[-log q]`` over all pairs of a positive and a negative frame.

    ``q`` is the probability mass of the positive frame under a softmax computed jointly over
    both frames' cells, so ``-log q = softplus(LSE(O^-) - LSE(O^+))``.

    Args:
        logits_pos: ``(P, h, w)`` logits of positive frames.
        logits_neg: ``(Q, h, w)`` logits of negative frames.

    Returns:
        The mean over the ``P * Q`` pairs.
    """
    lse_pos = torch.logsumexp(logits_pos.flatten(1), dim=1)  # (P,)
    lse_neg = torch.logsumexp(logits_neg.flatten(1), dim=1)  # (Q,)
    return F.softplus(lse_neg[None, :] - lse_pos[:, None]).mean()


def nemo_losses(
    z_consecutive: tuple[torch.Tensor, torch.Tensor],
    z_distant: tuple[torch.Tensor, torch.Tensor],
    logits_distant: torch.Tensor,
    logits_neg: torch.Tensor,
    *,
    beta: float = 10.0,
    w_variation: float = 2.0,
    w_slowness: float = 10.0,
    w_presence: float = 1.0,
    extent: torch.Tensor | None = None,
    w_extent: float = 0.0,
) -> dict[str, torch.Tensor]:
    """The three terms and their weighted sum (paper III-B, III-C).

    Args:
        z_consecutive: Locations ``(B, 2)`` of frames ``t`` and ``t + 1``.
        z_distant: Locations ``(B, 2)`` of frames ``t`` and ``t + d``.
        logits_distant: ``(2B, h, w)`` logits of the distant pairs' frames (the presence
            loss's positives).
        logits_neg: ``(B, h, w)`` logits of negative frames.
        beta: Variation scale.
        w_variation: Weight of the variation term (paper 2).
        w_slowness: Weight of the slowness term (paper 10).
        w_presence: Weight of the presence term (paper 1).
        extent: The extent head's loss on the minibatch (`lfd_nemo.extent.extent_loss`), when
            the head trains with the network (not in the paper).
        w_extent: Its weight.

    Returns:
        ``{"variation", "slowness", "presence", "total"}`` scalar tensors, and ``"extent"``
        when given.

    Raises:
        FloatingPointError: A term is not finite (the caller may restart or stop).
    """
    terms = {
        "variation": variation_loss(*z_distant, beta=beta),
        "slowness": slowness_loss(*z_consecutive),
        "presence": presence_loss(logits_distant, logits_neg),
    }
    terms["total"] = (
        w_variation * terms["variation"]
        + w_slowness * terms["slowness"]
        + w_presence * terms["presence"]
    )
    if extent is not None:
        terms["extent"] = extent
        terms["total"] = terms["total"] + w_extent * extent
    for name, value in terms.items():
        if not math.isfinite(float(value.detach())):
            raise FloatingPointError(f"loss term {name!r} is not finite: {float(value.detach())}")
    return terms
