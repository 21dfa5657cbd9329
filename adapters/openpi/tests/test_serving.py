"""mail_sdk.serving: episodes, replay of a re-sent query, clear errors, protocol lookup."""

import numpy as np
import pytest

from mail_probe import CAMERAS, ProbePolicy, episode_observations
from mail_sdk.plugins import PluginError
from mail_sdk.serving import EpisodeInfo, ServedPolicy, serve


def pieces(obs):
    return {n: f.pixels for n, f in obs.frames.items()}, obs.proprio


def test_same_query_resent_is_replayed_not_recomputed():
    """A client retrying after a lost reply must not advance the policy's sampling."""
    policy = ProbePolicy()
    served = ServedPolicy(policy)
    obs = episode_observations(0)
    ep = EpisodeInfo(id="s-1", seed=5, step=0, query=0)
    a, _ = served.act(ep, obs[0].instruction, *pieces(obs[0]))
    b, _ = served.act(ep, obs[0].instruction, *pieces(obs[0]))
    assert served.queries == 1 and a is b
    ep1 = ep.model_copy(update={"query": 1, "step": 8})
    served.act(ep1, obs[1].instruction, *pieces(obs[1]))
    assert served.queries == 2


def test_new_episode_resets_with_its_seed_and_matches_in_process():
    policy = ProbePolicy()
    served = ServedPolicy(policy)
    obs = episode_observations(1)
    local = ProbePolicy()
    for episode, seed in (("s-1", 3), ("s-2", 4)):
        local.reset(seed, obs[0].instruction)
        for o in obs:
            ep = EpisodeInfo(id=episode, seed=seed, step=o.step, query=o.query)
            got, _ = served.act(ep, o.instruction, *pieces(o))
            assert np.array_equal(got.actions, local.act(o).actions)
    assert policy.resets == [(3, "lift the cube"), (4, "lift the cube")]


@pytest.mark.parametrize("mutate, match", [
    (lambda im, pr: ({k: v for k, v in im.items() if k != "agentview"}, pr),
     "no entry for camera 'agentview'"),
    (lambda im, pr: ({**im, "agentview": np.zeros((10, 10, 3), np.uint8)}, pr),
     r"camera 'agentview' \(request for query 0\): expected uint8 image of shape \(24, 32, 3\)"),
    (lambda im, pr: (im, pr[:5]), "state has 5 entries; policy 'probe' declares proprio_dim=9"),
    (lambda im, pr: (im, np.array(["a"] * 9)), "state must be numeric"),
    (lambda im, pr: (im, np.full(9, np.nan)), "proprio must be finite"),
])
def test_bad_requests_name_the_cause(mutate, match):
    served = ServedPolicy(ProbePolicy(), name="probe")
    obs = episode_observations(0)[0]
    images, proprio = mutate(*pieces(obs))
    with pytest.raises(ValueError, match=match):
        served.act(EpisodeInfo(id="x"), obs.instruction, images, proprio)


def test_provenance_travels_into_the_observation():
    served = ServedPolicy(ProbePolicy())
    obs = episode_observations(0)[0]
    images, proprio = pieces(obs)
    images["agentview"] = None
    ep = EpisodeInfo(id="x", provenance={"sideview": "predicted"})
    o = served.observation(ep, "lift", images, proprio)
    assert o.frames["sideview"].provenance.value == "predicted"
    assert o.frames["agentview"].pixels is None and not o.frames["agentview"].available
    assert o.frames[CAMERAS[0].name].provenance.value == "camera"


def test_policy_returning_a_wrong_shape_is_caught_server_side():
    class Wrong(ProbePolicy):
        def act(self, observation):
            from mail_sdk import ActionChunk
            return ActionChunk(actions=np.zeros((3, 7)))

    served = ServedPolicy(Wrong(), name="wrong")
    obs = episode_observations(0)[0]
    with pytest.raises(ValueError, match=r"policy 'wrong' returned a chunk of shape \(3, 7\); "
                                         r"its spec declares \(8, 7\)"):
        served.act(EpisodeInfo(id="x"), obs.instruction, *pieces(obs))


def test_not_a_policy():
    with pytest.raises(TypeError, match="is not a Policy with a PolicySpec"):
        ServedPolicy(object())


def test_serve_unknown_protocol_and_bad_option():
    with pytest.raises(PluginError, match="unknown protocol 'grot'. Did you mean 'groot'?"):
        serve(ProbePolicy(), "grot")
    with pytest.raises(PluginError, match=r"protocol 'openpi' .*invalid options: api_kye: "
                                          "unknown field"):
        serve(ProbePolicy(), "openpi", api_kye="x")


def test_binding_beyond_loopback_warns():
    with pytest.warns(UserWarning, match="exposes the policy beyond this machine"):
        server = serve(ProbePolicy(), "openpi", host="0.0.0.0", port=0)
    server.close()


def test_each_client_session_gets_its_own_policy_instance():
    """Two rollout workers interleaving on one server get what two in-process policies give."""
    made = []

    def factory():
        made.append(ProbePolicy())
        return made[-1]

    served = ServedPolicy(ProbePolicy(), factory=factory, sessions=2)
    obs = episode_observations(2)
    want = {}
    for seed in (1, 2):
        local = ProbePolicy()
        local.reset(seed, obs[0].instruction)
        want[seed] = [local.act(o).actions for o in obs]
    got = {1: [], 2: []}
    for o in obs:  # interleaved query by query
        for seed in (1, 2):
            ep = EpisodeInfo(id=f"w{seed}-1", session=f"w{seed}", seed=seed, step=o.step,
                             query=o.query)
            got[seed].append(served.act(ep, o.instruction, *pieces(o))[0].actions)
    assert len(made) == 1 and served.instances == 2  # the second one made on demand
    for seed in (1, 2):
        assert all(np.array_equal(w, g) for w, g in zip(want[seed], got[seed]))


def test_too_many_clients_is_a_clear_error_not_different_actions():
    served = ServedPolicy(ProbePolicy(), name="probe")  # no factory: one instance
    obs = episode_observations(2)

    def ep(worker, q):
        return EpisodeInfo(id=f"{worker}-1", session=worker, seed=1, step=8 * q, query=q)

    served.act(ep("a", 0), obs[0].instruction, *pieces(obs[0]))
    served.act(ep("b", 0), obs[0].instruction, *pieces(obs[0]))  # takes the only instance
    with pytest.raises(ValueError, match=r"holds no state for episode 'a-1' at query 1: .*"
                                         r"more than sessions=1 clients were active"):
        served.act(ep("a", 1), obs[1].instruction, *pieces(obs[1]))


def test_a_restarted_server_refuses_to_continue_an_episode_it_never_saw():
    served = ServedPolicy(ProbePolicy(), name="probe")
    o = episode_observations(0)[3]
    with pytest.raises(ValueError, match="holds no state for episode 'x-4' at query 3: the "
                                         "server restarted"):
        served.act(EpisodeInfo(id="x-4", seed=0, step=o.step, query=3), o.instruction,
                   *pieces(o))
