"""The Foxglove WebSocket server seen by a real WebSocket client (``websockets``)."""

import asyncio
import socket
import threading

import numpy as np
import pytest
from foxglove.messages import SceneUpdate

from foxglove_helpers import FoxgloveClient
from morphorod_core.parameters import ShootParams
from morphorod_core.shoot import Shoot
from morphorod_ros.foxglove import FoxgloveError, FoxgloveSink


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Feeder(threading.Thread):
    """Feeds the sink a stepping shoot (as the node does per tick) until stopped."""

    def __init__(self, sink, shoot, period=0.02):
        super().__init__(daemon=True)
        self.sink, self.shoot, self.period = sink, shoot, period
        self.states = {}  # plant time (ns) → positions
        self.stop_event = threading.Event()

    def run(self):
        shoot = self.shoot
        while not self.stop_event.is_set():
            self.states[round(shoot.t * 1e9)] = shoot.positions
            self.sink.publish_state(shoot.t, shoot.positions, shoot.quaternions, shoot.curvature,
                                    2 * shoot.params["radius"], shoot.light, "world")
            self.sink.publish_diagnostics(shoot.t, 0, "running", {"plant_time": shoot.t,
                                                                  "length": shoot.length})
            shoot.step(60.0)
            self.stop_event.wait(self.period)


@pytest.fixture
def sink():
    s = FoxgloveSink(port=0, namespace="/lab1")
    yield s
    s.close()


def test_channels_schemas_and_decoded_messages(sink):
    shoot = Shoot(ShootParams(), n_elements=16)
    shoot.set_light((0.0, 1.0, 0.0))
    feeder = Feeder(sink, shoot)
    feeder.start()

    async def session():
        client = FoxgloveClient(sink.url)
        await client.connect()
        try:
            await client.wait_for_channels(["/lab1/scene", "/lab1/tip", "/lab1/diagnostics"])
            await client.subscribe(["/lab1/scene", "/lab1/tip", "/lab1/diagnostics"])
            got = await client.messages({"/lab1/scene": 3, "/lab1/tip": 3,
                                         "/lab1/diagnostics": 2})
        finally:
            await client.close()
        return client, got

    try:
        client, got = asyncio.run(session())
    finally:
        feeder.stop_event.set()
        feeder.join(10)
    assert client.subprotocol in ("foxglove.sdk.v1", "foxglove.websocket.v1")
    assert "time" in client.server_info["capabilities"]
    channels = client.channels
    assert channels["/lab1/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert channels["/lab1/scene"]["encoding"] == "protobuf"
    assert channels["/lab1/tip"]["schemaName"] == "foxglove.Point3InFrame"
    assert channels["/lab1/diagnostics"]["encoding"] == "json"
    assert client.times and client.times == sorted(client.times)  # server time = plant time

    for log_time, scene in got["/lab1/scene"]:
        (shoot_entity,) = [e for e in scene.entities if e.id == "shoot"]
        t = shoot_entity.timestamp.seconds + shoot_entity.timestamp.nanos * 1e-9
        assert log_time == round(t * 1e9)
        points = np.array([[p.x, p.y, p.z] for p in shoot_entity.lines[0].points])
        assert np.array_equal(points, feeder.states[log_time])
        (light,) = [e for e in scene.entities if e.id == "light"]
        assert len(light.arrows) == 1
    for log_time, tip in got["/lab1/tip"]:
        assert (tip.point.x, tip.point.y, tip.point.z) == tuple(feeder.states[log_time][-1])
    for log_time, diag in got["/lab1/diagnostics"]:
        assert round(diag["plant_time"] * 1e9) == log_time and diag["message"] == "running"
        assert diag["timestamp"]["sec"] == int(diag["plant_time"])


def test_a_taken_port_is_a_clear_error(sink):
    with pytest.raises(FoxgloveError, match=f"cannot serve Foxglove on 127.0.0.1:{sink.port}"):
        FoxgloveSink(port=sink.port)


def test_scene_schema_is_the_sdk_one():
    assert SceneUpdate.get_schema().name == "foxglove.SceneUpdate"
