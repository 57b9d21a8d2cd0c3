"""Grid counts in a grasp's own frame (pcfgrasp.ops.grasp_frame) against a brute-force reference."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from pcfgrasp.ops.grasp_frame import (
    APPROACH_BINS,
    APPROACH_START,
    APPROACH_STEP,
    CLOSING_BINS,
    CLOSING_START,
    CLOSING_STEP,
    GRID_CELLS,
    LATERAL_BINS,
    LATERAL_STEP,
    closing_bins,
    grasp_frame_occupancy,
    grid_cells,
)


def _reference(c: torch.Tensor, b: torch.Tensor, a: torch.Tensor, cloud: torch.Tensor,
               step: float = CLOSING_STEP) -> torch.Tensor:
    """One grasp and one point at a time, in float64."""
    bins = round(CLOSING_BINS * CLOSING_STEP / step)
    out = torch.zeros(c.shape[0], c.shape[1], bins * LATERAL_BINS * APPROACH_BINS, dtype=torch.float64)
    for s in range(c.shape[0]):
        for g in range(c.shape[1]):
            x, z = b[s, g].double(), a[s, g].double()
            y = torch.linalg.cross(z, x)
            for p in cloud[s].double():
                d = p - c[s, g].double()
                i = math.floor((float(d @ x) - CLOSING_START) / step)
                j = math.floor(abs(float(d @ y)) / LATERAL_STEP)
                k = math.floor((float(d @ z) - APPROACH_START) / APPROACH_STEP)
                if 0 <= i < bins and j < LATERAL_BINS and 0 <= k < APPROACH_BINS:
                    out[s, g, (i * LATERAL_BINS + j) * APPROACH_BINS + k] += 1
    return out


def _frames(b: int, n: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    x = F.normalize(torch.randn(b, n, 3, generator=gen), dim=-1)
    z = torch.randn(b, n, 3, generator=gen)
    z = F.normalize(z - (z * x).sum(-1, keepdim=True) * x, dim=-1)
    return x, z


def test_counts_match_a_brute_force_reference() -> None:
    gen = torch.Generator().manual_seed(3)
    c = torch.randn(2, 7, 3, generator=gen) * 0.03
    cloud = torch.randn(2, 300, 3, generator=gen) * 0.04
    x, z = _frames(2, 7, gen)
    got = grasp_frame_occupancy(c, x, z, cloud)
    assert got.shape == (2, 7, GRID_CELLS) and got.dtype == torch.float32
    assert got.sum() > 50  # the reference below is not trivially empty
    torch.testing.assert_close(got.double(), _reference(c, x, z, cloud), rtol=0, atol=0)


@pytest.mark.parametrize("step", [0.005, 0.004])
def test_finer_closing_cells_match_the_reference(step: float) -> None:
    gen = torch.Generator().manual_seed(4)
    c = torch.randn(2, 5, 3, generator=gen) * 0.03
    cloud = torch.randn(2, 300, 3, generator=gen) * 0.04
    x, z = _frames(2, 5, gen)
    got = grasp_frame_occupancy(c, x, z, cloud, closing_step=step)
    assert got.shape == (2, 5, grid_cells(step)) and grid_cells(step) == round(0.12 / step) * 8
    assert got.sum() > 30
    torch.testing.assert_close(got.double(), _reference(c, x, z, cloud, step), rtol=0, atol=0)
    # the finer cells split the 1 cm cells: summing pairs of 5 mm cells gives the default counts
    if step == 0.005:
        fine = got.reshape(2, 5, 12, 2, LATERAL_BINS * APPROACH_BINS).sum(3).reshape(2, 5, GRID_CELLS)
        assert torch.equal(fine, grasp_frame_occupancy(c, x, z, cloud))


def test_closing_step_must_divide_the_grid() -> None:
    assert closing_bins() == CLOSING_BINS and grid_cells() == GRID_CELLS
    assert closing_bins(0.005) == 24
    for bad in (0.007, 0.0, -0.01, 0.5, True):
        with pytest.raises(ValueError, match="closing_step"):
            closing_bins(bad)
    one = torch.zeros(1, 1, 3)
    with pytest.raises(ValueError, match="closing_step"):
        x, z = one + torch.tensor([1.0, 0, 0]), one + torch.tensor([0, 0, 1.0])
        grasp_frame_occupancy(one, x, z, one, 0.007)


def test_known_cells_of_an_axis_aligned_grasp() -> None:
    # contact at the origin, closing along +x, approach along +z: y = z x x = +y
    c = torch.zeros(1, 1, 3)
    x = torch.tensor([[[1.0, 0.0, 0.0]]])
    z = torch.tensor([[[0.0, 0.0, 1.0]]])
    pts = torch.tensor([[
        [0.0451, 0.0, 0.001],    # closing cell 5 (0.04 <= x + 0.01 < 0.06 -> floor 5), lateral 0, approach 2
        [0.0451, -0.015, 0.001],  # the same but |y| = 1.5 cm: lateral 1
        [0.0451, 0.025, 0.0],    # |y| >= 2 cm: outside
        [-0.02, 0.0, 0.0],       # behind the grid: outside
        [0.005, 0.0, -0.029],    # closing cell 1, approach cell 0
        [0.2, 0.0, 0.0],         # beyond 11 cm: outside
    ]])
    got = grasp_frame_occupancy(c, x, z, pts)[0, 0]

    def cell(i: int, j: int, k: int) -> int:
        return (i * LATERAL_BINS + j) * APPROACH_BINS + k

    expected = torch.zeros(GRID_CELLS)
    expected[cell(5, 0, 2)] = 1
    expected[cell(5, 1, 2)] = 1
    expected[cell(1, 0, 0)] = 1
    assert torch.equal(got, expected)
    # the counts do not depend on the sign of y (the two finger sides are folded together)
    mirrored = pts * torch.tensor([1.0, -1.0, 1.0])
    assert torch.equal(grasp_frame_occupancy(c, x, z, mirrored)[0, 0], expected)


def test_chunks_bf16_autocast_and_empty_inputs() -> None:
    gen = torch.Generator().manual_seed(5)
    c = torch.randn(1, 700, 3, generator=gen) * 0.03
    cloud = torch.randn(1, 1500, 3, generator=gen) * 0.04  # 700 x 1500 pairs: several row chunks
    x, z = _frames(1, 700, gen)
    full = grasp_frame_occupancy(c, x, z, cloud)
    parts = torch.cat([grasp_frame_occupancy(c[:, i : i + 50], x[:, i : i + 50], z[:, i : i + 50], cloud)
                       for i in range(0, 700, 50)], dim=1)
    assert torch.equal(full, parts)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert torch.equal(grasp_frame_occupancy(c, x, z, cloud), full)
    assert grasp_frame_occupancy(c[:, :0], x[:, :0], z[:, :0], cloud).shape == (1, 0, GRID_CELLS)
    assert grasp_frame_occupancy(c, x, z, cloud[:, :0]).sum() == 0


def test_bad_arguments_name_themselves() -> None:
    c = torch.zeros(1, 4, 3)
    with pytest.raises(ValueError, match="baseline"):
        grasp_frame_occupancy(c, torch.zeros(1, 3, 3), c, c)
    with pytest.raises(ValueError, match="approach"):
        grasp_frame_occupancy(c, c, c.double(), c)
    with pytest.raises(ValueError, match="cloud"):
        grasp_frame_occupancy(c, c, c, torch.zeros(2, 4, 3))
    with pytest.raises(ValueError, match="contacts"):
        grasp_frame_occupancy(torch.zeros(4, 3), c, c, c)
