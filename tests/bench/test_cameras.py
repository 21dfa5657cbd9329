"""An arm's per-task camera mapping (issue 20: PickPlaceCan has frontview where the other
embedded tasks have sideview): the env seen through the policy's camera names."""

import numpy as np
import pytest

from mail_sdk import CameraSpec, Role
from mail_sdk.bench.cameras import CameraMapError, CameraView
from mail_sdk.bench.engine import Worker
from mail_sdk.bench.protocol import BenchConfig, BenchError, run_bench
from mail_sdk.bench.store import ResultsStore
from mail_sdk.hookspecs import hookimpl
from mail_thirdparty_fixture.toybench import SIZE, ToyEnv, ToyServo, ToySuite


class FrontServo(ToyServo):
    """The toy servo, but its second third-person camera is called ``toy_front``."""

    def __init__(self):
        super().__init__()
        cams = [c if c.name != "toy_side" else CameraSpec(
            name="toy_front", role=Role.THIRD_PERSON, height=SIZE, width=SIZE)
            for c in self.spec.cameras]
        self.spec = self.spec.model_copy(update={"cameras": tuple(cams)})

    def act(self, obs):
        frames = {("toy_side" if k == "toy_front" else k): v for k, v in obs.frames.items()}
        return super().act(obs.model_copy(update={"frames": frames}))


class Plugin:
    @hookimpl
    def register_policies(register):
        register("front-servo", lambda: FrontServo())


@pytest.fixture
def worker(toy):
    toy.register(Plugin, name="cameras-test")
    w = Worker(toy)
    yield w
    w.close()


def test_view_renames_renders_the_mapped_camera_and_hides_the_one_it_replaces():
    suite = ToySuite()
    env = ToyEnv(suite.tasks[0])
    env.reset(suite.scenes("reach")[0])
    view = CameraView(env, {"toy_front": "toy_side"}, "reach")
    assert [c.name for c in view.spec.cameras] == ["toy_wrist", "toy_top", "toy_front"]
    assert view.spec.cameras[2].role is Role.THIRD_PERSON
    assert np.array_equal(view.render(["toy_front"])["toy_front"],
                          env.render(["toy_side"])["toy_side"])
    assert view.snapshot() == env.snapshot() and view.state_digest() == env.state_digest()
    swap = CameraView(env, {"toy_top": "toy_side", "toy_side": "toy_top"})
    got = swap.render(["toy_top", "toy_side"])
    want = env.render(["toy_top", "toy_side"])
    assert np.array_equal(got["toy_top"], want["toy_side"])
    assert np.array_equal(got["toy_side"], want["toy_top"])
    hide = CameraView(env, {"toy_top": "toy_side"})  # toy_side now shown as toy_top only
    assert [c.name for c in hide.spec.cameras] == ["toy_wrist", "toy_top"]
    with pytest.raises(CameraMapError, match=r"task 'reach' map 'toy_front' to env camera "
                                             r"'frontview', which the env does not have; its "
                                             r"cameras: toy_side, toy_top, toy_wrist"):
        CameraView(env, {"toy_front": "frontview"}, "reach")


def test_one_arm_covers_tasks_with_different_camera_names(worker, kit):
    # Fed toy_side under the name toy_front, FrontServo is the toy servo rollout for rollout.
    plain = worker.run(kit.job(kit.arm("plain"), "reach", 1))
    mapped = kit.arm("front", "front-servo", cameras={"reach": {"toy_front": "toy_side"}})
    res = worker.run(kit.job(mapped, "reach", 1))
    assert res.record.status == "ok" and res.record.success == plain.record.success
    assert np.array_equal(res.actions, plain.actions)
    # without the mapping: the stage and the fix are named (not "making the routes")
    bare = worker.run(kit.job(kit.arm("front", "front-servo"), "reach", 1))
    assert bare.record.status == "errored"
    assert bare.record.error.startswith("matching the policy's cameras to the env's: ")
    assert "policy expects camera 'toy_front'" in bare.record.error
    assert "cameras: {TASK: {toy_front: ENV_CAMERA}}" in bare.record.error


def test_arm_cameras_of_an_unknown_task_are_one_clear_error(toy, kit, tmp_path):
    arm = kit.arm("front", "front-servo", cameras={"reahc": {"toy_front": "toy_side"}})
    with ResultsStore(tmp_path / "s.sqlite") as store, \
            pytest.raises(BenchError, match="arm 'front': cameras: suite 'toy' has no task "
                                            "'reahc'; tasks: reach, reach-low"):
        run_bench([arm], store, BenchConfig(suite="toy", workers=0), manager=toy)
