"""A toy world for protocol tests: a cursor on a row of cells, 3 discrete actions, an RGB image observation.

Registered as "toy" on import, so a worker loads it with ``--plugins tests.toy_world --worlds toy``.
It publishes one stream (the cursor as ``valet.Scalars``) when rendering, to show that streams
are the world's, not the service's.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from common.keys import Topic
from common.messages import core_pb2
from services.simulator.world import (ActionSpec, ObservationSpec, State, StreamSpec, WorldEntry, WorldSpec, control_dt_ns,
                                      register_world)


@dataclasses.dataclass(frozen=True)
class ToyParams:
    cells: int = 8
    goal: int = 6
    control_dt_s: float = 0.05
    max_steps: int = 40
    render: bool = False


class ToyWorld:
    name = "toy"
    MOVES = (0, -1, 1)

    def __init__(self, params: ToyParams | None = None):
        self.params = params or ToyParams()

    @classmethod
    def spec(cls, params: ToyParams | None = None) -> WorldSpec:
        p = params or ToyParams()
        return WorldSpec(
            name="toy", control_dt_ns=control_dt_ns(p.control_dt_s),
            actions=ActionSpec(size=1, discrete=3, labels=("stay", "left", "right")),
            observations=(ObservationSpec("image", (p.cells, p.cells, 3), image="rgb8"), ObservationSpec("position", ())),
            streams=(StreamSpec(Topic.SCALARS, core_pb2.Scalars),), series=("position",), metrics=("final_position",),
            render_param="render",
        )

    def _state(self, pos: int, step: int, reward: float, info: dict) -> State:
        p = self.params
        img = np.zeros((p.cells, p.cells, 3), np.uint8)
        img[:, p.goal] = (0, 200, 0)
        img[:, pos] = (255, 255, 255)
        at_goal = pos == p.goal
        return State(pos, step * control_dt_ns(p.control_dt_s), step, {"image": img, "position": np.array(float(pos))}, reward,
                     {"goal": float(at_goal)}, at_goal or step >= p.max_steps, {**info, "task_success": at_goal})

    def reset(self, seed: int, params: ToyParams | None = None) -> State:
        if params is not None:
            self.params = params
        return self._state(0, 0, 0.0, {"seed": seed, "params": self.params})

    def step(self, state: State, action) -> State:
        a = int(self.spec(self.params).actions.check(action)[0])
        pos = int(np.clip(state.data + self.MOVES[a], 0, self.params.cells - 1))
        return self._state(pos, state.step + 1, 1.0 if pos == self.params.goal else -0.01, dict(state.info))

    def metrics(self, state: State) -> dict[str, float]:
        return {"final_position": float(state.data)}

    def sensor_frame(self, state: State) -> tuple[int, int]:
        return state.sim_time_ns, state.data

    def stream_messages(self, frame):
        t, pos = frame
        yield Topic.SCALARS, core_pb2.Scalars(stamp_ns=t, values={"position": float(pos)})


register_world("toy", WorldEntry(__name__, "ToyWorld", "ToyParams"))
