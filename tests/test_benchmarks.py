"""The benchmarks' own arithmetic: busy time of overlapping intervals, and which compiled operations are products."""

import jax
import jax.numpy as jnp

from benchmarks.profile_train import busy_time, hlo_index


def test_busy_time_is_the_length_of_the_union():
    assert busy_time([]) == 0
    assert busy_time([(0, 2), (1, 3), (5, 6), (5.5, 5.7)]) == 4
    assert busy_time([(10, 20), (0, 1), (12, 15)]) == 11


def test_hlo_index_finds_the_products_of_a_compiled_function():
    a, b = jnp.ones((64, 32)), jnp.ones((32, 16))
    hlo = jax.jit(lambda a, b: jnp.tanh(a @ b) + jnp.exp(a).sum()).lower(a, b).compile().as_text()
    products, op_names = hlo_index(hlo)
    assert products and all(name in op_names for name in products)
    reductions = {name for name, op_name in op_names.items() if op_name.endswith("/reduce_sum")}
    assert reductions and not reductions & products  # the exp-sum is no product
