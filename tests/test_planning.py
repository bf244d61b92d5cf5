"""Beam search: a Markov model with known best beams, brute force over all V^T plans, greedy, batching, composition."""

import dataclasses
import itertools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from plate_jax import planning
from plate_jax.models import DDN, Ensemble, PlanningTransformer
from plate_jax.planning import beam_search, plan, transition_log_prior

MODEL = PlanningTransformer(num_actions=3, max_len=4, d_model=16, num_layers=2, num_heads=2, mlp_dim=32, dropout=0.0)
OBS = jax.random.normal(jax.random.key(0), (5, 4, 8))


def init(model, horizon=3):
    return model.init(jax.random.key(1), jnp.zeros((1, horizon + 1, 8)), jnp.zeros((1, horizon), jnp.int32))


# A Markov chain over 3 actions: P(a_1) and P(a_2 | a_1). Greedy takes 0 then 0 (0.5 * 0.4 = 0.2); the best plan is
# 1 then 0 (0.4 * 0.9 = 0.36); the third best is (0, 1) (0.5 * 0.35 = 0.175).
START = np.array([0.5, 0.4, 0.1])
TRANSITION = np.array([[0.4, 0.35, 0.25], [0.9, 0.05, 0.05], [0.2, 0.2, 0.6]])


def markov_step(states_KxS, prev_K, index, carry):
    del index
    logits_KxV = jnp.log(jnp.where(prev_K[:, None] < 0, START[None], jnp.asarray(TRANSITION)[prev_K]))
    return logits_KxV, jnp.zeros((len(prev_K), 3, 1)), carry


def markov_search(beam_size, **options):
    return beam_search(markov_step, jnp.zeros(1), jnp.zeros(beam_size), horizon=2, beam_size=beam_size, **options)


def all_markov_plans():
    return {(a, b): START[a] * TRANSITION[a, b] for a in range(3) for b in range(3)}


def test_markov_model_best_beams_are_known():
    beams = markov_search(3)
    np.testing.assert_array_equal(beams.actions, [[1, 0], [0, 0], [0, 1]])
    np.testing.assert_allclose(jnp.exp(beams.score), [0.36, 0.2, 0.175], rtol=1e-6)
    np.testing.assert_allclose(beams.score, beams.log_prob)
    np.testing.assert_array_equal(markov_search(1).actions, [[0, 0]])  # greedy misses the best plan
    np.testing.assert_array_equal(markov_search(2).actions, [[1, 0], [0, 0]])


def test_markov_model_exhaustive_beam_is_the_sorted_list_of_all_plans():
    beams = markov_search(9)
    expected = sorted(all_markov_plans().items(), key=lambda item: -item[1])
    np.testing.assert_allclose(jnp.exp(beams.score), [p for _, p in expected], rtol=1e-6)
    for actions, (seq, p) in zip(np.asarray(beams.actions).tolist(), expected, strict=True):
        assert START[actions[0]] * TRANSITION[actions[0], actions[1]] == pytest.approx(p), (actions, seq)
    assert np.all(np.isneginf(markov_search(12).score[9:]))  # only 9 plans exist


def test_discrepancy_constraint_prunes_steps_far_below_the_best():
    # Step 1: action 1 is log(0.5 / 0.4) = 0.22 below the best, action 2 further, so a bound of 0.2 keeps action 0
    # only. Step 2 after 0: action 1 is log(0.4 / 0.35) = 0.13 below the best (kept), action 2 0.47 (pruned).
    beams = markov_search(9, max_discrepancy=0.2)
    assert np.asarray(beams.actions)[np.isfinite(beams.score)].tolist() == [[0, 0], [0, 1]]
    # A bound of 1 prunes (2, .), (1, 1) and (1, 2), none of the three best plans.
    np.testing.assert_array_equal(markov_search(3, max_discrepancy=1.0).actions, markov_search(3).actions)
    assert int(np.isfinite(markov_search(9, max_discrepancy=1.0).score).sum()) == 4


def test_transition_prior_is_added_with_its_weight():
    prior = np.log(np.array([[0.01, 0.01, 0.98]] * 3 + [[1 / 3] * 3]))  # favours action 2 after anything
    beams = markov_search(9, log_prior=jnp.asarray(prior), prior_weight=2.0)
    expected = {k: np.log(p) + 2.0 * (prior[3, k[0]] + prior[k[0], k[1]]) for k, p in all_markov_plans().items()}
    best = max(expected, key=expected.get)
    assert tuple(beams.actions[0].tolist()) == best == (0, 2)
    for actions, score, log_prob in zip(np.asarray(beams.actions).tolist(), beams.score, beams.log_prob, strict=True):
        assert float(score) == pytest.approx(expected[tuple(actions)], rel=1e-5)
        assert float(log_prob) == pytest.approx(np.log(all_markov_plans()[tuple(actions)]), rel=1e-5)


def test_transition_prior_counts_training_plans():
    prior = np.exp(transition_log_prior(np.array([[0, 1], [0, 1], [2, 1]]), 3, smoothing=1.0))
    np.testing.assert_allclose(prior[3], [3 / 6, 1 / 6, 2 / 6])  # first actions 0, 0, 2 plus one each
    np.testing.assert_allclose(prior[0], [1 / 5, 3 / 5, 1 / 5])  # 0 -> 1 twice
    np.testing.assert_allclose(prior[1], [1 / 3] * 3)  # never followed
    with pytest.raises(ValueError, match="smoothing"):
        transition_log_prior(np.zeros((1, 2), int), 3, smoothing=0.0)


def plate_reference(model, params, obs_O, goal_O, actions):
    """log p of a fixed plan and its states, re-running the transformer on the whole prefix at every step (no cache)."""
    start_S, goal_S = model.apply(params, jnp.stack([obs_O, goal_O])[None], goal_O[None], method=model.encode)[0]
    states, goal_1xS = start_S[None, None], goal_S[None]  # [1, 1, S], [1, S]
    prev, log_prob = jnp.array([[-1]]), 0.0
    for t, action in enumerate(actions):
        hidden, logits, _ = model.apply(params, states, prev, goal_1xS, method=model.step)
        log_prob += jax.nn.log_softmax(logits[0, t])[action]
        next_state = model.apply(params, hidden[:, t : t + 1], jnp.array([[action]]), method=model.next_state)
        states = jnp.concatenate([states, next_state], 1)
        prev = jnp.concatenate([prev, jnp.array([[action]])], 1)
    return float(log_prob), states[0]


def ddn_reference(model, params, obs_O, goal_O, actions):
    """log p of a fixed plan under the DDN policy, rolling its dynamics forward."""
    state, goal = model.apply(params, obs_O, goal_O, 1, len(actions), method="plan_start")
    states, log_prob = [state], 0.0
    for action in actions:
        logits, next_KxVxS, goal = model.apply(params, states[-1][None], jnp.array([-1]), 0, goal, method="plan_step")
        log_prob += jax.nn.log_softmax(logits[0])[action]
        states.append(next_KxVxS[0, action])
    return float(log_prob), jnp.stack(states)


@pytest.mark.parametrize(
    "kind", ["plate", "plate with the goal state in every token", "plate, states after a_t", "ddn"]
)
def test_exhaustive_beam_equals_brute_force_with_the_cached_decode(kind):
    """K >= V^T returns every plan, sorted; scores and states equal re-running the model on each whole prefix."""
    models = {
        "plate": MODEL,
        "plate with the goal state in every token": MODEL.clone(goal_input=True),
        "plate, states after a_t": MODEL.clone(goal_input=True, state_sees_action=True),  # the state head sees a_t
        "ddn": DDN(num_actions=3, hidden=16),
    }
    model = models[kind]
    params = init(model)
    result = plan(model, params, OBS[:2, 0], OBS[:2, -1], horizon=3, beam_size=27)
    for i in range(2):
        brute = {}
        for actions in itertools.product(range(3), repeat=3):
            if kind != "ddn":
                brute[actions] = plate_reference(model, params, OBS[i, 0], OBS[i, -1], actions)
            else:
                brute[actions] = ddn_reference(model, params, OBS[i, 0], OBS[i, -1], actions)
        order = sorted(brute, key=lambda a: -brute[a][0])
        np.testing.assert_array_equal(result.beams.actions[i], order)
        np.testing.assert_allclose(result.beams.log_prob[i], [brute[a][0] for a in order], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(result.beams.states[i], [brute[a][1] for a in order], atol=1e-5)
        np.testing.assert_array_equal(result.actions[i], order[0])


def test_beam_size_one_is_greedy():
    params = init(MODEL)
    result = plan(MODEL, params, OBS[:, 0], OBS[:, -1], horizon=3)
    for i in range(len(OBS)):
        actions = []
        for _ in range(3):  # step by step: the most likely next action given the greedy prefix
            candidates = [plate_reference(MODEL, params, OBS[i, 0], OBS[i, -1], (*actions, a))[0] for a in range(3)]
            actions.append(int(np.argmax(candidates)))
        assert result.actions[i].tolist() == actions
        log_prob, states = plate_reference(MODEL, params, OBS[i, 0], OBS[i, -1], actions)
        assert float(result.log_prob[i]) == pytest.approx(log_prob, rel=1e-5)
        np.testing.assert_allclose(result.states[i], states, atol=1e-5)
    assert len({tuple(a) for a in np.asarray(result.actions).tolist()}) > 1  # not a constant plan


def test_one_sample_alone_equals_the_same_sample_in_a_batch():
    params = init(MODEL)
    batch = plan(MODEL, params, OBS[:, 0], OBS[:, -1], horizon=3, beam_size=4)
    alone = plan(MODEL, params, OBS[3:4, 0], OBS[3:4, -1], horizon=3, beam_size=4)
    for field in ("actions", "score", "states"):
        np.testing.assert_allclose(getattr(alone.beams, field)[0], getattr(batch.beams, field)[3], atol=1e-5)


def test_same_shapes_do_not_retrace(monkeypatch):
    chex.clear_trace_counter()
    monkeypatch.setattr(planning, "beam_search", chex.assert_max_traces(planning.beam_search, n=1))
    model = PlanningTransformer(num_actions=3, max_len=2, d_model=8, num_layers=1, num_heads=1, mlp_dim=8)
    prior = jnp.asarray(transition_log_prior(np.array([[0, 1]]), 3))
    for seed in range(3):  # new parameters, observations and prior weight: the same compiled search
        params = model.init(jax.random.key(seed), jnp.zeros((1, 3, 8)), jnp.zeros((1, 2), jnp.int32))
        obs = jax.random.normal(jax.random.key(10 + seed), (4, 8))
        result = plan(model, params, obs, obs, horizon=2, beam_size=2, log_prior=prior, prior_weight=float(seed))
        result.actions.block_until_ready()


def test_plan_composes_with_an_outer_jit_vmap_and_scan():
    params = init(MODEL)
    obs_2xBxO, goal_2xBxO = OBS[:4, 0].reshape(2, 2, 8), OBS[:4, -1].reshape(2, 2, 8)

    @jax.jit
    def outer(obs_2xBxO, goal_2xBxO):
        def body(total, pair):
            obs_BxO, goal_BxO = pair  # vmapped one trajectory at a time inside: plan sees batches of 1
            actions = jax.vmap(lambda o, g: plan(MODEL, params, o[None], g[None], horizon=3, beam_size=3).actions[0])(
                obs_BxO, goal_BxO
            )
            return total + actions.sum(), actions

        return jax.lax.scan(body, 0, (obs_2xBxO, goal_2xBxO))

    total, actions = outer(obs_2xBxO, goal_2xBxO)
    direct = plan(MODEL, params, OBS[:4, 0], OBS[:4, -1], horizon=3, beam_size=3).actions
    np.testing.assert_array_equal(actions.reshape(4, 3), direct)
    assert int(total) == int(direct.sum())


def test_bad_horizons_and_shapes_are_refused_at_trace_time():
    with pytest.raises(ValueError, match="exceeds the model's max_len 4"):
        plan(MODEL, init(MODEL), OBS[:, 0], OBS[:, -1], horizon=5)
    with pytest.raises(ValueError, match=r"obs_start \(5, 8\) and obs_goal \(8,\) must both be \[B, \*obs_shape\]"):
        plan(MODEL, init(MODEL), OBS[:, 0], OBS[0, -1], horizon=3)


def next_log_probs(params, obs_O, goal_O, prefix):
    """log p(a | prefix) [V] of the next action, re-running the transformer on the whole prefix (no cache)."""
    start_S, goal_S = MODEL.apply(params, jnp.stack([obs_O, goal_O])[None], goal_O[None], method=MODEL.encode)[0]
    states, goal_1xS, prev = start_S[None, None], goal_S[None], jnp.array([[-1, *prefix]])
    for t in range(len(prefix)):  # the predicted states of the prefix, step by step
        hidden, _, _ = MODEL.apply(params, states, prev[:, : t + 1], goal_1xS, method=MODEL.step)
        next_state = MODEL.apply(params, hidden[:, t : t + 1], prev[:, t + 1 : t + 2], method=MODEL.next_state)
        states = jnp.concatenate([states, next_state], 1)
    _, logits, _ = MODEL.apply(params, states, prev, goal_1xS, method=MODEL.step)
    return jax.nn.log_softmax(logits[0, len(prefix)])


def test_an_ensemble_scores_plans_by_its_members_averaged_log_probabilities():
    members = [init(MODEL) for _ in range(2)]
    members[1] = MODEL.init(jax.random.key(7), jnp.zeros((1, 4, 8)), jnp.zeros((1, 3), jnp.int32))
    stacked = {"params": jax.tree.map(lambda a, b: jnp.stack([a, b]), members[0]["params"], members[1]["params"])}
    result = plan(Ensemble(MODEL), stacked, OBS[:1, 0], OBS[:1, -1], horizon=3, beam_size=27)
    expected = {}
    for actions in itertools.product(range(3), repeat=3):
        score = 0.0
        for t in range(3):  # the members' mean log-probabilities, renormalised over the next action
            mean = jnp.mean(jnp.stack([next_log_probs(p, OBS[0, 0], OBS[0, -1], actions[:t]) for p in members]), 0)
            score += float(jax.nn.log_softmax(mean)[actions[t]])
        expected[actions] = score
    order = sorted(expected, key=lambda a: -expected[a])
    np.testing.assert_array_equal(result.beams.actions[0], order)
    np.testing.assert_allclose(result.beams.log_prob[0], [expected[a] for a in order], rtol=1e-4, atol=1e-5)
    assert result.states.shape == (1, 4, 2 * MODEL.state_dim)  # the members' states side by side


def test_an_ensemble_of_one_plans_as_its_member():
    params = init(MODEL)
    one = {"params": jax.tree.map(lambda x: x[None], params["params"])}
    alone = plan(MODEL, params, OBS[:, 0], OBS[:, -1], horizon=3, beam_size=4)
    ensemble = plan(Ensemble(MODEL), one, OBS[:, 0], OBS[:, -1], horizon=3, beam_size=4)
    np.testing.assert_array_equal(ensemble.beams.actions, alone.beams.actions)
    np.testing.assert_allclose(ensemble.beams.score, alone.beams.score, rtol=1e-5)


@dataclasses.dataclass(frozen=True)
class MarkovPlanner:
    """The Markov chain above behind plan's model interface (no parameters, no state)."""

    def apply(self, params, *args, method):
        if method == "plan_start":
            return jnp.zeros(1), jnp.zeros(args[2])
        return markov_step(*args)


def renormalised_plans(allowed) -> dict:
    """p(plan | only the actions in `allowed`): each step's probabilities renormalised over them (brute force)."""
    allowed = sorted(allowed)
    first = START[allowed] / START[allowed].sum()
    out = {}
    for i, a in enumerate(allowed):
        after = TRANSITION[a, allowed] / TRANSITION[a, allowed].sum()
        out.update({(a, b): first[i] * after[j] for j, b in enumerate(allowed)})
    return out


def test_an_action_mask_renormalises_over_the_allowed_actions():
    beams = markov_search(9, action_mask=jnp.array([True, False, True]))
    expected = sorted(renormalised_plans({0, 2}).items(), key=lambda item: -item[1])
    live = np.isfinite(beams.score)
    assert live.sum() == 4 and [tuple(a) for a in np.asarray(beams.actions)[live].tolist()] == [k for k, _ in expected]
    np.testing.assert_allclose(np.exp(beams.log_prob[live]), [p for _, p in expected], rtol=1e-6)


def test_task_aware_search_is_the_brute_force_marginal_over_the_top_tasks():
    task_actions = jnp.array([[True, True, False], [False, True, True], [True, False, True]])
    task_probs = np.array([0.5, 0.3, 0.2])
    obs = jnp.zeros((1, 2))
    kwargs = dict(horizon=2, beam_size=9, task_actions=task_actions, task_log_probs=jnp.log(task_probs)[None])
    for top_k in (1, 2, 3):
        marginal = {}
        for c in np.argsort(-task_probs)[:top_k]:
            for plan_, p in renormalised_plans(np.flatnonzero(task_actions[c])).items():
                marginal[plan_] = marginal.get(plan_, 0.0) + task_probs[c] * p
        result = plan(MarkovPlanner(), {}, obs, obs, task_top_k=top_k, **kwargs)
        live = np.isfinite(result.beams.score[0])
        found = map(tuple, np.asarray(result.beams.actions[0])[live].tolist())
        got = dict(zip(found, np.exp(result.beams.score[0][live]), strict=True))
        assert got.keys() == marginal.keys()  # every plan once
        for key, p in marginal.items():
            assert got[key] == pytest.approx(p, rel=1e-5), (top_k, key)
        assert tuple(result.actions[0].tolist()) == max(marginal, key=marginal.get)
    hard = plan(MarkovPlanner(), {}, obs, obs, task_top_k=1, **kwargs)
    masked = plan(MarkovPlanner(), {}, obs, obs, horizon=2, beam_size=9, action_mask=task_actions[:1])
    np.testing.assert_array_equal(hard.beams.actions, masked.beams.actions)
    np.testing.assert_allclose(hard.beams.score, masked.beams.score + np.log(0.5), rtol=1e-6)


def test_plan_log_prob_is_exact_and_sums_to_one_over_all_plans():
    params = init(MODEL)
    all_plans = np.array(list(itertools.product(range(3), repeat=3)), np.int32)  # V^T = 27
    obs = OBS[:2]
    total = [
        np.exp(planning.plan_log_prob(MODEL, params, jnp.repeat(obs[i : i + 1, 0], 27, 0),
                                      jnp.repeat(obs[i : i + 1, -1], 27, 0), all_plans)).sum()
        for i in range(2)
    ]  # fmt: skip
    np.testing.assert_allclose(total, 1.0, rtol=1e-5)
    result = plan(MODEL, params, obs[:, 0], obs[:, -1], horizon=3, beam_size=5)
    for k in range(5):
        scored = planning.plan_log_prob(MODEL, params, obs[:, 0], obs[:, -1], result.beams.actions[:, k])
        np.testing.assert_allclose(scored, result.beams.log_prob[:, k], rtol=1e-5, atol=1e-6)


def test_viterbi_is_the_brute_force_best_of_a_first_order_scorer_and_exhaustive_beam_agrees():
    v, t, weight = 4, 3, 0.7
    unary_BxTxV = jax.nn.log_softmax(jax.random.normal(jax.random.key(3), (6, t, v)) * 2)
    log_prior = jax.nn.log_softmax(jax.random.normal(jax.random.key(4), (v + 1, v)) * 2)
    actions, score = planning.viterbi(unary_BxTxV, log_prior, weight)
    u, prior = np.asarray(unary_BxTxV), np.asarray(log_prior)
    for b in range(6):
        scores = {
            seq: sum(u[b, i, a] for i, a in enumerate(seq))
            + weight * (prior[v, seq[0]] + sum(prior[a, c] for a, c in itertools.pairwise(seq)))
            for seq in itertools.product(range(v), repeat=t)
        }
        best = max(scores, key=scores.get)
        assert tuple(actions[b].tolist()) == best
        assert float(score[b]) == pytest.approx(scores[best], rel=1e-5)
        beams = beam_search(planning.unary_step_fn(unary_BxTxV[b]), jnp.zeros(1), None, horizon=t,
                            beam_size=v**t, log_prior=log_prior, prior_weight=weight)  # fmt: skip
        assert tuple(beams.actions[0].tolist()) == best
        assert float(beams.score[0]) == pytest.approx(scores[best], rel=1e-5)
