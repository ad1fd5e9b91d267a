"""Tests for warp_het.rl.grid_input (the first layer on packed grid rows, every method, and the
C++ kernel of "set_cells") and the policy and PPO update on packed rows: each is the dense
network on `layout.to_dense(rows)`."""

import os
import shutil
import warnings

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import example, given, settings, strategies as st
from hypothesis.extra import numpy as hnp

from warp_het.rl import fused, grid_input, grid_sparse
from warp_het.rl.batch import check_batch
from warp_het.rl.policy import PolicyConfig, SharedPolicy
from warp_het.rl.ppo import Learner, PPOSettings
from warp_het.obs_layout import ObsLayout

# 61 cells: the codes end inside a word (padding bytes), as a real grid's may.
LAYOUT = ObsLayout(dim=7 + 61 * 5, vector=7, cells=61, tags=5)
METHODS = [name for name in grid_input.GRID_LAYERS if name != "auto"]
DENSE_METHODS = ["dense", "dense_by_tag"]
assert METHODS == DENSE_METHODS + ["set_cells"]


def dense_rows(codes: np.ndarray, vector: np.ndarray, layout: ObsLayout = LAYOUT) -> np.ndarray:
    """The dense float32 rows of cell codes uint8 [B, cells] and vector features [B, vector]."""
    out = np.zeros((len(codes), layout.dim), np.float32)
    out[:, :layout.vector] = vector
    grid = out[:, layout.vector:].reshape(len(codes), layout.cells, layout.tags)
    rows, cells = np.nonzero(codes)
    grid[rows, cells, codes[rows, cells].astype(np.intp) - 1] = 1.0
    return out


def random_rows(count: int, seed: int, layout: ObsLayout = LAYOUT, empty: float = 0.4):
    """(packed rows, dense rows) as torch float32: random one-hot cells, `empty` of them empty."""
    rng = np.random.default_rng(seed)
    codes = np.where(rng.random((count, layout.cells)) < empty, 0, rng.integers(1, layout.tags + 1,
                                                                                (count, layout.cells)))
    dense = dense_rows(codes, rng.normal(size=(count, layout.vector)), layout)
    return torch.from_numpy(layout.pack(dense)), torch.from_numpy(dense)


def layer(seed: int = 0, hidden: int = 32, layout: ObsLayout = LAYOUT):
    gen = torch.Generator().manual_seed(seed)
    weight = torch.randn(hidden, layout.dim, generator=gen).requires_grad_()
    bias = torch.randn(hidden, generator=gen).requires_grad_()
    return weight, bias


def linear_and_grads(rows, weight, bias, method, dtype, grad, layout=LAYOUT):
    """(z, dW, db) of one method, or of F.linear on dense rows if `method` is None (in dtype)."""
    weight.grad = bias.grad = None
    if method is None:
        z = F.linear(rows.to(dtype), weight.to(dtype), bias.to(dtype))
    else:
        z = grid_input.grid_linear(rows, layout, weight, bias, method, dtype)
    z.backward(grad.to(z.dtype))
    return z.detach().float(), weight.grad.clone(), bias.grad.clone()


def rel(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = a.detach().double(), b.detach().double()
    return float((a - b).norm() / b.norm())


@pytest.mark.parametrize("method", METHODS)
def test_every_method_is_the_dense_linear_in_float32(method):
    """z = X W^T + b and the weight and bias gradients, to float32 rounding (chunked paths too:
    1,100 rows are 3 forward chunks)."""
    rows, dense = random_rows(1100, seed=1)
    weight, bias = layer()
    grad = torch.randn(1100, 32, generator=torch.Generator().manual_seed(2))
    ref = linear_and_grads(dense, weight, bias, None, torch.float32, grad)
    got = linear_and_grads(rows, weight, bias, method, torch.float32, grad)
    assert got[0].dtype == torch.float32
    for name, a, b in zip(("z", "weight grad", "bias grad"), got, ref):
        assert rel(a, b) < 1e-5, name


@pytest.mark.parametrize("method", DENSE_METHODS)
def test_dense_methods_in_bfloat16_are_the_bfloat16_linear(method):
    """In bfloat16 the one-hot is exact and W, the vector part and z are rounded as by the dense
    bfloat16 F.linear: the same values (up to a bfloat16 unit where a reordered sum rounds the
    other way), and within bfloat16 rounding of float32 (measured: 2.5e-3). "dense" rounds dW
    per chunk of EXPAND_ROWS rows and adds the chunks in float32: that is its reference."""
    rows, dense = random_rows(1100, seed=3)
    weight, bias = layer(seed=1)
    grad = torch.randn(1100, 32, generator=torch.Generator().manual_seed(4))
    exact = linear_and_grads(dense, weight, bias, None, torch.float32, grad)
    bf16 = list(linear_and_grads(dense, weight, bias, None, torch.bfloat16, grad))
    if method == "dense":
        step, grad_z = grid_input.EXPAND_ROWS, grad.bfloat16()
        bf16[1] = sum(grad_z[lo:lo + step].t().mm(dense[lo:lo + step].bfloat16()).float()
                      for lo in range(0, 1100, step))
    got = linear_and_grads(rows, weight, bias, method, torch.bfloat16, grad)
    for name, a, b, c in zip(("z", "weight grad", "bias grad"), got, bf16, exact):
        assert rel(a, b) < 1e-3, name
        assert rel(a, c) < 1e-2, name
    for a, b in zip(got[:2], bf16[:2]):
        assert bool(((a - b).abs() <= 2.0 ** -6 * b.abs() + 1e-6).all())  # two units in the last place


@settings(max_examples=40, deadline=None)
@given(codes=hnp.arrays(np.uint8, st.tuples(st.integers(0, 9), st.just(13)), elements=st.integers(0, 5)),
       method=st.sampled_from(METHODS), seed=st.integers(0, 2**16))
@example(codes=np.zeros((3, 13), np.uint8), method="set_cells", seed=0)
@example(codes=np.zeros((3, 13), np.uint8), method="dense_by_tag", seed=0)
@example(codes=np.full((2, 13), 5, np.uint8), method="set_cells", seed=0)
@example(codes=np.full((2, 13), 1, np.uint8), method="dense", seed=0)
@example(codes=np.full((2, 13), 1, np.uint8), method="set_cells", seed=0)
@example(codes=np.zeros((0, 13), np.uint8), method="dense_by_tag", seed=0)
@example(codes=np.zeros((0, 13), np.uint8), method="set_cells", seed=0)
@example(codes=np.zeros((0, 13), np.uint8), method="dense", seed=0)
def test_any_codes_give_the_dense_linear(codes, method, seed):
    """Any cell codes (all empty, all full, one row, no rows) through any method: the dense Linear."""
    layout = ObsLayout(dim=3 + 13 * 5, vector=3, cells=13, tags=5)
    rng = np.random.default_rng(seed)
    dense = torch.from_numpy(dense_rows(codes, rng.normal(size=(len(codes), 3)), layout))
    rows = torch.from_numpy(layout.pack(dense.numpy()))
    weight, bias = layer(seed, hidden=8, layout=layout)
    grad = torch.from_numpy(rng.normal(size=(len(codes), 8)).astype(np.float32))
    ref = linear_and_grads(dense, weight, bias, None, torch.float32, grad)
    got = linear_and_grads(rows, weight, bias, method, torch.float32, grad, layout)
    for a, b in zip(got, ref):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)


def test_strided_and_gathered_rows_are_read_alike():
    rows, dense = random_rows(64, seed=5)
    weight, bias = layer()
    with torch.no_grad():
        expected = F.linear(dense[::3], weight, bias)
        for picked in (rows[::3], rows.index_select(0, torch.arange(0, 64, 3))):
            torch.testing.assert_close(grid_input.grid_linear(picked, LAYOUT, weight, bias, "auto"), expected,
                                       rtol=1e-5, atol=1e-5)


def test_errors_name_the_problem():
    rows, _ = random_rows(4, seed=6)
    weight, bias = layer()
    with pytest.raises(ValueError, match=r"packed rows must be float32 \[B, 23\], got torch.float32 \[4, 22\]"):
        grid_input.grid_linear(rows[:, :22], LAYOUT, weight, bias, "dense")
    with pytest.raises(ValueError, match=r"packed rows must be float32 \[B, 23\], got torch.bfloat16"):
        grid_input.grid_linear(rows.to(torch.bfloat16), LAYOUT, weight, bias, "dense")
    bad = rows.clone()
    bad.view(torch.uint8)[1, LAYOUT.code_offset + 3] = 6
    with pytest.raises(ValueError, match=r"cell codes must lie in \[0, 5\].*got 6"):
        grid_input.grid_linear(bad, LAYOUT, weight, bias, "set_cells")
    with pytest.raises(ValueError, match=r"grid_layer must be one of \['auto', 'dense', 'dense_by_tag', "
                                         r"'set_cells'\], got 'sparse'"):
        grid_input.grid_linear(rows, LAYOUT, weight, bias, "sparse")
    with pytest.raises(ValueError, match=r"weight must be \[hidden, 312\]"):
        grid_input.grid_linear(rows, LAYOUT, weight[:, :300], bias, "dense")
    with pytest.raises(ValueError, match="needs a packed grid layout"):
        grid_input.grid_linear(rows, ObsLayout.dense(23), weight[:, :23], bias, "dense")
    with pytest.raises(ValueError, match=r"grid_layer must be one of \['auto', 'dense', 'dense_by_tag', "
                                         r"'set_cells'\], got 'coo'"):
        PolicyConfig(grid_layer="coo")
    policy = SharedPolicy(LAYOUT, PolicyConfig(hidden_sizes=(8,)))
    with pytest.raises(ValueError, match=r"obs must have shape \[B, 23\], got \[4, 312\]"):
        policy(torch.zeros(4, LAYOUT.dim))


# ----------------------------------------------------------------------------- the policy


def policy_pair(dtype: str, grid_layer: str = "auto", hidden=(64,), seed: int = 0, dense_dtype: str | None = None):
    """(packed-input policy, dense-input policy) with the same weights, heads made non-trivial;
    the dense one's matmuls in `dense_dtype` (None: `dtype`)."""
    torch.manual_seed(seed)
    config = PolicyConfig(hidden_sizes=hidden, compute_dtype=dtype, grid_layer=grid_layer)
    packed = SharedPolicy(LAYOUT, config)
    with torch.no_grad():
        packed.policy_head.weight.normal_(0, 0.3)
        packed.trunk[0].bias.normal_(0, 0.1)
    dense = SharedPolicy(LAYOUT.dim, PolicyConfig(hidden_sizes=hidden, compute_dtype=dense_dtype or dtype))
    dense.load_state_dict(packed.state_dict())
    return packed, dense


def test_a_packed_policy_has_the_dense_parameters():
    packed, dense = policy_pair("float32")
    assert (packed.obs_dim, packed.obs_width, packed.layout) == (312, 23, LAYOUT)
    assert (dense.obs_dim, dense.obs_width, dense.layout) == (312, 312, ObsLayout.dense(312))
    assert packed.grid_layer == "set_cells" and dense.grid_layer is None  # float32: the kernel
    assert {k: v.shape for k, v in packed.state_dict().items()} == {k: v.shape for k, v in dense.state_dict().items()}
    assert packed.trunk[0].weight.shape == (64, 312)
    dense.load_state_dict(packed.state_dict())  # and back: a checkpoint loads in either form
    packed.load_state_dict(dense.state_dict())


@pytest.mark.parametrize("dtype, grid_layer, dense_dtype, tol, grad_tol", [
    ("float32", "auto", "float32", 1e-5, 3e-5),  # float32 rounding
    # the dense bfloat16 policy's rounding, within a bfloat16 flip (measured 2e-4)
    ("bfloat16", "dense_by_tag", "bfloat16", 3e-3, 9e-3),
    # set_cells' first layer is float32 in a bfloat16 policy: against the float32 dense policy,
    # the bfloat16 rounding of the layers after it (measured: outputs 3.7e-3, gradients 5.3e-2)
    ("bfloat16", "set_cells", "float32", 1e-2, 1e-1),
])
@pytest.mark.parametrize("hidden", [(64,), (32, 16)])
def test_packed_policy_is_the_dense_policy(dtype, grid_layer, dense_dtype, tol, grad_tol, hidden):
    """Logits and value (no-grad sampling path, autograd `heads`, `fused.mlp_heads`) and every
    parameter's gradient on packed rows equal the dense policy's on their dense form, to the
    rounding the two differ by."""
    packed, dense = policy_pair(dtype, grid_layer, hidden=hidden, dense_dtype=dense_dtype)
    rows, dense_obs = random_rows(600, seed=7)
    grad = torch.randn(600, 4, generator=torch.Generator().manual_seed(8))
    with torch.no_grad():
        expected = dense.heads(dense_obs)
        assert rel(packed.heads_inference(rows), dense.heads_inference(dense_obs)) < tol
        assert rel(packed.heads(rows), expected) < tol
        logits, value = packed(rows)
        assert rel(torch.cat([logits, value[:, None]], 1), expected) < tol
    dense_out = dense.heads(dense_obs)
    dense_out.backward(grad)
    for network in ("autograd", "fused"):
        packed.zero_grad(set_to_none=True)
        out = packed.heads(rows) if network == "autograd" else fused.mlp_heads(packed, rows)
        assert out.dtype == torch.float32
        assert rel(out, dense_out) < tol, network
        out.backward(grad)
        for (name, param), ref in zip(packed.named_parameters(), dense.parameters()):
            assert param.grad.dtype == torch.float32
            assert rel(param.grad, ref.grad) < grad_tol, (network, name)


# ----------------------------------------------------------------------------- the PPO update


def packed_batch(policy: SharedPolicy, size: int, seed: int):
    """A PPO batch of packed rows, and the same batch with the rows dense."""
    rows, dense = random_rows(size, seed)
    gen = torch.Generator().manual_seed(seed)
    actions, logprobs, values = policy.act(rows, generator=gen)
    batch = {"obs": rows, "actions": actions, "logprobs": logprobs - 0.2 * torch.rand(size, generator=gen),
             "values": values, "advantages": torch.randn(size, generator=gen),
             "returns": torch.randn(size, generator=gen)}
    return batch, dict(batch, obs=dense)


@pytest.mark.parametrize("implementation", ["autograd", "fused"])
@pytest.mark.parametrize("grid_layer", ["dense_by_tag", "set_cells"])
def test_ppo_update_on_packed_rows_is_the_dense_update(implementation, grid_layer):
    """One whole update (3 epochs x 4 minibatches, Adam) of the packed and the dense policy,
    float32: the same metrics and parameters to float rounding."""
    packed, dense = policy_pair("float32", grid_layer)
    batch, dense_batch = packed_batch(packed, 512, seed=9)
    settings = PPOSettings(minibatch_count=4, implementation=implementation, entropy_coef=0.05)
    got = Learner(packed, settings, seed=3).update(batch)
    expected = Learner(dense, settings, seed=3).update(dense_batch)
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, rel=1e-4, abs=1e-6), key
    for a, b in zip(packed.parameters(), dense.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_ppo_update_in_bfloat16_on_packed_rows_stays_close():
    """bfloat16 matmuls on packed rows (the default first layer of this CPU), proximal update, 3
    epochs x 4 minibatches; the policy stays within Adam's step size of the dense bfloat16 update."""
    packed, dense = policy_pair("bfloat16")
    batch, dense_batch = packed_batch(packed, 512, seed=10)
    settings = PPOSettings(minibatch_count=4)
    got = Learner(packed, settings, seed=3).update(batch, proximal=True)
    expected = Learner(dense, settings, seed=3).update(dense_batch, proximal=True)
    assert got["policy_loss"] == pytest.approx(expected["policy_loss"], rel=0.05, abs=1e-3)
    assert got["value_loss"] == pytest.approx(expected["value_loss"], rel=0.01)
    for a, b in zip(packed.parameters(), dense.parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=12 * 3e-4)  # 12 Adam steps of lr 3e-4


def test_batch_checks_of_packed_rows():
    packed, _ = policy_pair("float32")
    batch, dense_batch = packed_batch(packed, 16, seed=11)
    settings = PPOSettings(minibatch_count=2)
    assert check_batch(batch, packed, settings) == 16
    with pytest.raises(ValueError, match=r"batch\['obs'\] must have shape \[N, 23\], got \[16, 312\]"):
        check_batch(dense_batch, packed, settings)
    with pytest.raises(ValueError, match="must stay float32"):
        check_batch(dict(batch, obs=batch["obs"].double()), packed, settings)
    bad = batch["obs"].clone()
    bad.view(torch.uint8)[0, LAYOUT.code_offset] = 9
    with pytest.raises(ValueError, match=r"batch\['obs'\]: cell codes must lie in \[0, 5\]"):
        check_batch(dict(batch, obs=bad), packed, settings)
    bad = batch["obs"].clone()
    bad[3, 2] = float("nan")
    with pytest.raises(FloatingPointError, match=r"batch\['obs'\] contains 1 non-finite"):
        check_batch(dict(batch, obs=bad), packed, settings)


def test_code_words_are_never_read_as_floats():
    """With 255 tags, four cells of code 255 make a word whose bits are a float32 NaN: the
    batch check, the policy and the update read it as bytes, never as a number."""
    layout = ObsLayout(dim=2 + 8 * 255, vector=2, cells=8, tags=255)
    codes = np.full((8, 8), 255, np.uint8)
    codes[::2, 3] = 0
    dense = torch.from_numpy(dense_rows(codes, np.ones((8, 2)), layout))
    rows = torch.from_numpy(layout.pack(dense.numpy()))
    assert bool(torch.isnan(rows[:, 2:]).any())
    torch.manual_seed(0)
    policy = SharedPolicy(layout, PolicyConfig(hidden_sizes=(8,), compute_dtype="float32"))
    reference = SharedPolicy(layout.dim, PolicyConfig(hidden_sizes=(8,), compute_dtype="float32"))
    reference.load_state_dict(policy.state_dict())
    with torch.no_grad():
        torch.testing.assert_close(policy.heads(rows), reference.heads(dense), rtol=1e-5, atol=1e-6)
        actions, logprobs, values = policy.act(rows)
    batch = {"obs": rows, "actions": actions, "logprobs": logprobs, "values": values,
             "advantages": torch.randn(8), "returns": torch.randn(8)}
    metrics = Learner(policy, PPOSettings(minibatch_count=2)).update(batch)
    assert np.isfinite(metrics["policy_loss"])


@pytest.fixture(scope="module", params=[1, 2, 3], ids=lambda types: f"{types}-type")
def arena_rows(request):
    """(layout, packed rows float32 [B, width]) of a stepped grid arena of 1, 2 or 3 types (Warp):
    the vector part is 8, 9 or 10 floats, so the codes start at another byte in each."""
    from warp_het.sim import presets
    from warp_het.sim.arena import ArenaBatch

    config = presets.by_types(request.param, sensor="grid")
    layout = config.obs_layout
    arenas = ArenaBatch(config, arena_count=2, seed=0)
    arenas.reset()
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs = arenas.step(rng.integers(0, 3, arenas.rows).astype(np.int32))[0]
    rows = torch.from_numpy(np.array(obs if obs.shape[1] == layout.width else layout.pack(obs), np.float32))
    assert layout.vector == 7 + request.param and layout.dim == 8000 + layout.vector
    return layout, rows


def test_real_arena_rows(arena_rows):
    """Rows of a stepped grid arena: every method is the float32 Linear on them (Table II's 256
    hidden units and an odd 100, which leaves the kernel a partial block of hidden units)."""
    layout, rows = arena_rows
    codes = grid_input.cell_codes(rows, layout)
    assert 200 < float((codes != 0).sum(1).float().mean()) < 1600  # walls, robots, tasks
    assert set(np.unique(codes.numpy())) >= {0, 1, 2}
    dense = torch.from_numpy(layout.to_dense(rows.numpy()))
    for hidden in (256, 100):
        weight, bias = layer(hidden=hidden, layout=layout)
        grad = torch.randn(len(rows), hidden, generator=torch.Generator().manual_seed(1))
        ref = linear_and_grads(dense, weight, bias, None, torch.float32, grad)
        for method in METHODS:
            got = linear_and_grads(rows, weight, bias, method, torch.float32, grad, layout)
            for name, a, b in zip(("z", "weight grad", "bias grad"), got, ref):
                assert rel(a, b) < 1e-5, (method, hidden, name)


# ----------------------------------------------------------------------------- the set_cells kernel


def test_set_cells_every_tag_and_empty_rows():
    """Rows all of one tag (each tag), empty rows and mixed rows in one batch: the dense Linear
    to float32 rounding, elementwise (dW and db too)."""
    layout = ObsLayout(dim=9 + 50 * 5, vector=9, cells=50, tags=5)
    rng = np.random.default_rng(12)
    codes = np.concatenate([np.full((3, 50), tag, np.uint8) for tag in range(6)]
                           + [rng.integers(0, 6, (40, 50)).astype(np.uint8)])
    dense = torch.from_numpy(dense_rows(codes, rng.normal(size=(len(codes), 9)), layout))
    rows = torch.from_numpy(layout.pack(dense.numpy()))
    for hidden in (8, 64, 70, 256):
        weight, bias = layer(seed=hidden, hidden=hidden, layout=layout)
        grad = torch.randn(len(codes), hidden, generator=torch.Generator().manual_seed(hidden))
        ref = linear_and_grads(dense, weight, bias, None, torch.float32, grad)
        got = linear_and_grads(rows, weight, bias, "set_cells", torch.float32, grad, layout)
        for a, b in zip(got, ref):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-4)
        weight.grad = None
        z = grid_input.grid_linear(rows[:0], layout, weight, bias, "set_cells")
        z.sum().backward()
        assert z.shape == (0, hidden) and not weight.grad.any()


def test_set_cells_bits_do_not_depend_on_the_thread_count():
    """z, dW and db bit for bit the same at 1 and 2 torch threads and across calls (2,500 rows:
    several row blocks of the forward and row passes of the weight gradient)."""
    rows, dense = random_rows(2500, seed=13)
    weight, bias = layer(seed=2, hidden=96)
    grad = torch.randn(2500, 96, generator=torch.Generator().manual_seed(3))
    before = torch.get_num_threads()
    results = []
    try:
        for threads in (1, 2, 1, 2):
            torch.set_num_threads(threads)
            results.append(linear_and_grads(rows, weight, bias, "set_cells", torch.float32, grad))
    finally:
        torch.set_num_threads(before)
    for other in results[1:]:
        for a, b in zip(results[0], other):
            assert torch.equal(a, b)
    ref = linear_and_grads(dense, weight, bias, None, torch.float32, grad)
    for a, b in zip(results[0], ref):
        assert rel(a, b) < 1e-5


def test_set_cells_without_a_compiler_falls_back_to_torch(monkeypatch):
    """A failed build (here: no compiler) warns once, in one line, and the layer (and a policy
    whose "auto" means "set_cells") runs the torch method instead, with the dense values."""
    from torch.utils import cpp_extension

    def no_compiler(*args, **kwargs):
        raise RuntimeError("Error building extension: g++: command not found")

    monkeypatch.setattr(grid_sparse, "_loaded", [])
    monkeypatch.setattr(cpp_extension, "load", no_compiler)
    with pytest.warns(RuntimeWarning, match=r"did not build \(Error building extension: g\+\+: command not "
                                            r"found\); the first layer uses the torch method dense_by_tag") as caught:
        assert grid_input.resolve_grid_layer("set_cells") == grid_input.FALLBACK_GRID_LAYER
    assert len(caught) == 1 and "\n" not in str(caught[0].message)
    assert grid_sparse.extension() is None  # tried once per process
    packed, dense = policy_pair("float32")
    assert packed.grid_layer == "dense_by_tag"
    rows, dense_obs = random_rows(50, seed=14)
    with torch.no_grad():
        assert rel(packed.heads(rows), dense.heads(dense_obs)) < 1e-5
    weight, bias = layer()
    grad = torch.randn(50, 32, generator=torch.Generator().manual_seed(5))
    got = linear_and_grads(rows, weight, bias, "set_cells", torch.float32, grad)
    for a, b in zip(got, linear_and_grads(dense_obs, weight, bias, None, torch.float32, grad)):
        assert rel(a, b) < 1e-5


def test_auto_is_dense_by_tag_in_bfloat16_with_amx_and_set_cells_elsewhere(monkeypatch):
    assert grid_input.auto_grid_layer(torch.bfloat16, amx=True) == "dense_by_tag"
    assert grid_input.auto_grid_layer(torch.bfloat16, amx=False) == "set_cells"  # AVX512-BF16 without AMX
    assert grid_input.auto_grid_layer(torch.float32, amx=True) == "set_cells"
    assert grid_input.auto_grid_layer(torch.float32, amx=False) == "set_cells"
    here = "dense_by_tag" if grid_input.amx_tiles() else "set_cells"
    assert grid_input.resolve_grid_layer("auto", torch.bfloat16) == here
    assert grid_input.resolve_grid_layer("auto", torch.float32) == "set_cells"  # the kernel builds here
    assert policy_pair("bfloat16")[0].grid_layer == here
    assert policy_pair("float32")[0].grid_layer == "set_cells"
    monkeypatch.setattr(grid_input, "amx_tiles", lambda: True)
    assert grid_input.resolve_grid_layer("auto", torch.bfloat16) == "dense_by_tag"
    assert SharedPolicy(LAYOUT, PolicyConfig(grid_layer="dense")).grid_layer == "dense"


def test_the_kernel_is_built_per_cpu(monkeypatch):
    """The extension's name hashes the CPU model and flags (a cache shared with another CPU
    rebuilds), torch's version, the compiler and the source."""
    name = grid_sparse.extension_name()
    assert name.startswith("warp_het_grid_sparse_") and name == grid_sparse.extension_name()
    assert grid_sparse.extension().__name__ == name
    assert torch.__version__ in grid_sparse.torch_version()
    names = {name}
    for attribute, value in (("cpu_signature", "model name : Other CPU\nflags : sse2"),
                             ("torch_version", "2.0.0+cpu 0123abc"), ("compiler", "c++: g++ (GCC) 9.1.0")):
        with monkeypatch.context() as patch:
            patch.setattr(grid_sparse, attribute, lambda value=value: value)
            names.add(grid_sparse.extension_name())
    assert len(names) == 4


def test_set_cells_is_built_wherever_a_compiler_is(monkeypatch):
    """Where the C++ compiler torch builds with (`$CXX`, else `c++`; or a `g++` beside it) is
    installed, the set_cells kernel must have been built: a failed build only warns and falls
    back, so without this test every other set_cells test would quietly test the torch method.
    Where there is none, the build fails with the one fallback warning."""
    compiler = shutil.which(os.environ.get("CXX", "c++")) or shutil.which("g++")
    if compiler:
        if grid_sparse.extension() is None:
            monkeypatch.setattr(grid_sparse, "_loaded", [])  # once more, to show why
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                grid_sparse.extension()
            pytest.fail(f"{compiler} is installed but the set_cells kernel did not build: "
                        + "; ".join(str(w.message) for w in caught))
        assert grid_sparse.extension().__name__ == grid_sparse.extension_name()
        assert grid_input.resolve_grid_layer("set_cells") == "set_cells"
    else:
        monkeypatch.setattr(grid_sparse, "_loaded", [])
        with pytest.warns(RuntimeWarning, match=r"the set_cells grid layer's C\+\+ kernel did not build .*; the "
                                                r"first layer uses the torch method dense_by_tag"):
            assert grid_sparse.extension() is None
        assert grid_input.resolve_grid_layer("set_cells") == grid_input.FALLBACK_GRID_LAYER
