"""Recordings carry what Foxglove's 3D panel reads: the URDF, FrameTransforms, SceneUpdates.

Read back with the ``mcap`` package and checked against the official schemas: every
``foxglove.*`` message is filled field by field into the protobuf message of that name, as
foxglove-sdk (``foxglove.messages``) defines it, refusing a field the schema does not have or a
value of the wrong type, and requiring every field of the schema (Foxglove's JSON schemas list
them all as required). ``/robot_description`` follows the convention Foxglove's 3D panel loads
a robot from: the topic of that name, a ``std_msgs/String`` whose ``data`` is the URDF. The
shipped layout (docs/foxglove-layout.json) is checked against foxglove-sdk's
``foxglove.layouts`` panel configurations."""

from __future__ import annotations

import base64
import json
import math
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from helpers.fake_source import FakeSource
from mcap.reader import make_reader

from spacearm.model import SpaceRobot
from spacearm.model.scene import quat_matrix, scene_for_robot
from spacearm.monitor import foxglove as fx
from spacearm.monitor.server import MonitorServer
from spacearm.monitor.view_api import ViewApi

pytest.importorskip("aiohttp")
fg_messages = pytest.importorskip("foxglove.messages")
fg_layouts = pytest.importorskip("foxglove.layouts")
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402
from google.protobuf.descriptor import FieldDescriptor  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
LAYOUT_FILE = ROOT / "docs" / "foxglove-layout.json"
# the schemas Foxglove's URDF layers take a robot description from (a topic source)
URDF_TOPIC_SCHEMAS = {"std_msgs/String", "std_msgs/msg/String"}
_TIME_TYPES = {"google.protobuf.Timestamp", "google.protobuf.Duration"}


def official(name: str):
    """The protobuf message class of Foxglove schema ``name`` (``foxglove.X``), built from the
    descriptor foxglove-sdk ships for it."""
    assert name.startswith("foxglove."), name
    cls = getattr(fg_messages, name.split(".", 1)[1], None)
    assert cls is not None, f"{name} is not a schema of foxglove-sdk"
    schema = cls.get_schema()
    assert (schema.name, schema.encoding) == (name, "protobuf")
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def _scalar(f: FieldDescriptor, v, where: str):
    t = f.type
    if t in (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT):
        assert isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v), \
            f"{where}: {v!r} is not a finite number"
        return float(v)
    if t == FieldDescriptor.TYPE_STRING:
        assert isinstance(v, str), f"{where}: {v!r} is not a string"
        return v
    if t == FieldDescriptor.TYPE_BOOL:
        assert isinstance(v, bool), f"{where}: {v!r} is not a boolean"
        return v
    if t == FieldDescriptor.TYPE_BYTES:
        assert isinstance(v, str), f"{where}: bytes are base64 text in JSON"
        return base64.b64decode(v, validate=True)
    if t == FieldDescriptor.TYPE_ENUM:
        assert isinstance(v, int) and not isinstance(v, bool), f"{where}: enum {v!r}"
        assert v in f.enum_type.values_by_number, f"{where}: {v} is no {f.enum_type.name}"
        return v
    assert isinstance(v, int) and not isinstance(v, bool), f"{where}: {v!r} is not an integer"
    if t in (FieldDescriptor.TYPE_UINT32, FieldDescriptor.TYPE_UINT64,
             FieldDescriptor.TYPE_FIXED32, FieldDescriptor.TYPE_FIXED64):
        assert v >= 0, f"{where}: {v} < 0"
    return v


def _time(msg, v, where: str) -> None:
    assert isinstance(v, dict) and set(v) == {"sec", "nsec"}, f"{where}: time is {{sec, nsec}}"
    assert all(isinstance(v[k], int) and not isinstance(v[k], bool) for k in v), where
    assert 0 <= v["nsec"] < 1_000_000_000, f"{where}: nsec {v['nsec']}"
    msg.seconds, msg.nanos = v["sec"], v["nsec"]


def fill(msg, obj: dict, where: str) -> None:
    """Fill protobuf ``msg`` from the JSON object ``obj`` (Foxglove's JSON encoding of it),
    strictly: every key a field, every field present, every value of its field's type."""
    fields = msg.DESCRIPTOR.fields_by_name
    assert isinstance(obj, dict), f"{where}: not an object"
    unknown = sorted(set(obj) - set(fields))
    assert not unknown, f"{where}: {unknown} are not fields of {msg.DESCRIPTOR.full_name}"
    missing = sorted(set(fields) - set(obj))
    assert not missing, f"{where}: missing {missing} of {msg.DESCRIPTOR.full_name}"
    for key, v in obj.items():
        f, at = fields[key], f"{where}.{key}"
        sub_type = f.message_type.full_name if f.message_type else None
        if f.is_repeated:
            assert isinstance(v, list), f"{at}: not an array"
            target = getattr(msg, key)
            for i, item in enumerate(v):
                if sub_type in _TIME_TYPES:
                    _time(target.add(), item, f"{at}[{i}]")
                elif sub_type:
                    fill(target.add(), item, f"{at}[{i}]")
                else:
                    target.append(_scalar(f, item, f"{at}[{i}]"))
        elif sub_type in _TIME_TYPES:
            _time(getattr(msg, key), v, at)
        elif sub_type:
            fill(getattr(msg, key), v, at)
            getattr(msg, key).SetInParent()
        else:
            setattr(msg, key, _scalar(f, v, at))


def check_official(schema_name: str, obj: dict, where: str):
    """``obj`` is a valid, complete ``schema_name`` message; returns the protobuf message."""
    msg = official(schema_name)()
    fill(msg, obj, where)
    return type(msg).FromString(msg.SerializeToString())     # it also encodes and decodes


def check_declared_schema(schema: dict, desc, where: str) -> None:
    """The channel's JSON schema lists exactly the official message's fields, recursively."""
    props = schema["properties"]
    assert set(props) == set(desc.fields_by_name), where
    assert set(schema.get("required", [])) <= set(props), where
    for name, f in desc.fields_by_name.items():
        if f.message_type is None or f.message_type.full_name in _TIME_TYPES:
            continue
        sub = props[name]
        if f.is_repeated:
            assert sub["type"] == "array", f"{where}.{name}"
            sub = sub.get("items")
            if sub is None:          # an array we always write empty
                continue
        check_declared_schema(sub, f.message_type, f"{where}.{name}")


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("fox") / "run.mcap"
    robot = SpaceRobot.builtin("zhou2017")
    srv = MonitorServer(FakeSource(rate_hz=200.0), record=path,
                        view=ViewApi([scene_for_robot(robot)]))
    srv.start_in_thread()
    time.sleep(1.5)
    srv.join()
    by_topic: dict[str, list] = {}
    schemas: dict[str, tuple[str, str, dict]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages():
            schemas[channel.topic] = (schema.name, schema.encoding, json.loads(schema.data))
            assert channel.message_encoding == "json"
            by_topic.setdefault(channel.topic, []).append((message, json.loads(message.data)))
        f.seek(0)
        attachments = list(make_reader(f).iter_attachments())
    return {"path": path, "robot": robot, "topics": by_topic, "schemas": schemas,
            "attachments": attachments, "summary": summary}


def test_existing_channels_stay(recording):
    for topic in ("/spacearm/telemetry", "/spacearm/status"):
        assert recording["topics"].get(topic), topic


def test_schemas_are_official(recording):
    s = recording["schemas"]
    assert s["/tf"][:2] == ("foxglove.FrameTransforms", "jsonschema")
    assert s["/spacearm/targets"][:2] == ("foxglove.SceneUpdate", "jsonschema")
    assert s["/robot_description"][:2] == ("std_msgs/String", "jsonschema")
    assert s["/robot_description"][0] in URDF_TOPIC_SCHEMAS
    # every schema of the recording named foxglove.* is one foxglove-sdk knows (the project's
    # own are named spacearm.*; a foxglove.RobotDescription would fail here)
    for topic, (name, _enc, schema) in s.items():
        assert name.startswith(("foxglove.", "spacearm.", "std_msgs/")), (topic, name)
        if name.startswith("foxglove."):
            check_declared_schema(schema, official(name).DESCRIPTOR, topic)
    assert s["/robot_description"][2]["properties"] == {"data": {"type": "string"}}


def test_robot_description_is_the_urdf_foxglove_loads(recording):
    # the URDF as the model resolved it (includes spliced in, tidied), with its visuals
    text = recording["robot"].display_urdf_text
    assert "<visual" in text and "xacro" not in text
    att = [a for a in recording["attachments"] if a.name == "robot.urdf"]
    assert len(att) == 1 and att[0].media_type == "application/xml"
    assert att[0].data.decode() == text
    (msg, desc), = recording["topics"]["/robot_description"]
    assert set(desc) == {"data"} and desc["data"] == text
    assert msg.log_time == min(m.log_time for m, _ in recording["topics"]["/tf"])  # first
    # its links are the frames /tf poses, so the panel can place every one
    links = {lk.get("name") for lk in ET.fromstring(desc["data"]).iter("link")}
    _, first = recording["topics"]["/tf"][0]
    assert links == {t["child_frame_id"] for t in first["transforms"]}


def test_every_message_is_a_complete_official_message(recording):
    for topic in ("/tf", "/spacearm/targets"):
        name = recording["schemas"][topic][0]
        msgs = recording["topics"][topic]
        assert len(msgs) > 10, topic
        for k, (message, obj) in enumerate(msgs):
            pb = check_official(name, obj, f"{topic}[{k}]")
            if topic == "/tf":        # the stamps are the log times, through the protobuf
                for t in pb.transforms:
                    assert t.timestamp.seconds * 10**9 + t.timestamp.nanos == message.log_time


def test_the_checker_refuses_what_foxglove_would_not_read(recording):
    """The strict check fails on an unknown field, a missing one or a wrong type."""
    _, obj = recording["topics"]["/tf"][0]
    bad = json.loads(json.dumps(obj))
    bad["transforms"][0]["translation"]["w"] = 0.0
    with pytest.raises(AssertionError, match="not fields of foxglove.Vector3"):
        check_official("foxglove.FrameTransforms", bad, "tf")
    bad = json.loads(json.dumps(obj))
    del bad["transforms"][0]["rotation"]
    with pytest.raises(AssertionError, match="missing"):
        check_official("foxglove.FrameTransforms", bad, "tf")
    bad = json.loads(json.dumps(obj))
    bad["transforms"][0]["child_frame_id"] = 3
    with pytest.raises(AssertionError, match="not a string"):
        check_official("foxglove.FrameTransforms", bad, "tf")
    with pytest.raises(AssertionError, match="not a schema of foxglove-sdk"):
        official("foxglove.RobotDescription")


def test_frame_transforms_compose_to_pinocchios_link_poses(recording):
    robot = recording["robot"]
    tfs = recording["topics"]["/tf"]
    samples = {m.log_time: s for m, s in recording["topics"]["/spacearm/sample"]}
    assert len(tfs) > 10
    m, d = robot.model, robot.model.createData()
    links = {"base_link", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "tcp"}
    for message, obj in tfs[:: max(1, len(tfs) // 8)]:
        world: dict[str, tuple[np.ndarray, np.ndarray]] = {"world": (np.zeros(3), np.eye(3))}
        for tf in obj["transforms"]:
            r = tf["rotation"]
            assert abs(np.linalg.norm([r["x"], r["y"], r["z"], r["w"]]) - 1) < 1e-9
            pp, pR = world[tf["parent_frame_id"]]           # parents come first
            p = np.array([tf["translation"][a] for a in "xyz"])
            R = quat_matrix(r["w"], r["x"], r["y"], r["z"])
            world[tf["child_frame_id"]] = (pp + pR @ p, pR @ R)
        assert links <= set(world)
        # the same state through Pinocchio: the sample written at the same log time
        row = samples[message.log_time]
        s = robot.state(q=[row[f"q{i}"] for i in range(1, 8)],
                        base_pos_world=[row[f"base_{a}"] for a in "xyz"],
                        base_quat_wxyz=[row[f"base_q{a}"] for a in "wxyz"])
        pin.framesForwardKinematics(m, d, robot.pin_q(s))
        for name in links:
            M = d.oMf[m.getFrameId(name)]
            np.testing.assert_allclose(world[name][0], M.translation, atol=1e-9)
            np.testing.assert_allclose(world[name][1], M.rotation, atol=1e-9)


def test_scene_update_entities(recording):
    ids = set()
    for _, obj in recording["topics"]["/spacearm/targets"]:
        for e in obj["entities"]:
            assert e["frame_id"] == "world"
            ids.add(e["id"])
    assert {"ee_target", "ee", "ee_path", "attitude_target", "com"} <= ids


# ---- the layout ----------------------------------------------------------------------------

def _sdk_config(panel) -> dict:
    return json.loads(panel.to_json())["config"]


def _without_title(cfg: dict) -> dict:
    return {k: v for k, v in cfg.items() if k != "foxglovePanelTitle"}


def test_shipped_layout_is_the_codes():
    assert LAYOUT_FILE.is_file(), "regenerate with python -m spacearm.experiments.docs_numbers"
    assert json.loads(LAYOUT_FILE.read_text()) == fx.foxglove_layout(), \
        f"{LAYOUT_FILE} is stale: python -m spacearm.experiments.docs_numbers --write"


def test_layout_panels_are_foxglove_sdk_panel_configs():
    fl = fg_layouts
    lay = fx.foxglove_layout()
    cfg = lay["configById"]
    # the layout tree names exactly the configured panels
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(
            node["second"])
    assert sorted(leaves(lay["layout"])) == sorted(cfg)
    three = fl.ThreeDeePanel(config=fl.ThreeDeeConfig(
        follow_tf="world", fixed_frame="world", follow_mode="follow-none",
        camera_state=fl.ThreeDeeCameraState(distance=6.0, perspective=True, phi=60.0,
                                            theta_offset=45.0, target_offset=(0.0, 0.0, 0.0),
                                            fovy=45.0, near=0.01, far=1000.0),
        scene=fl.BaseRendererSceneSettings(
            transforms=fl.BaseRendererTransforms(show_label=False, axis_size=0.15)),
        topics={"/robot_description": fl.BaseRendererUrdfTopicSettings(visible=True),
                "/spacearm/targets": fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        layers={"grid": fl.BaseRendererGridLayerSettings(instance_id="grid", visible=True,
                                                         frame_id="world", size=10.0,
                                                         divisions=10)}))
    assert _without_title(cfg[fx.PANEL_3D]) == _sdk_config(three)
    for pid, column in ((fx.PANEL_ATT_ERR, "att_err_deg"), (fx.PANEL_EE_ERR, "ee_err_mm")):
        plot = fl.PlotPanel(config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=f"/spacearm/sample.{column}", enabled=True,
                                 label=column, timestamp_method="receiveTime")],
            show_legend=True, show_x_axis_labels=True, show_y_axis_labels=True))
        assert _without_title(cfg[pid]) == _sdk_config(plot)
    raw = fl.RawMessagesPanel(config=fl.RawMessagesConfig(topic_path="/spacearm/status"))
    assert _without_title(cfg[fx.PANEL_STATUS]) == _sdk_config(raw)
    # the panel ids' types are those of an exported layout
    assert {p.split("!")[0] for p in cfg} == {"3D", "Plot", "RawMessages"}


def test_layout_topics_and_paths_exist_in_a_recording(recording):
    cfg = fx.foxglove_layout()["configById"]
    topics = set(recording["topics"])
    assert set(cfg[fx.PANEL_3D]["topics"]) <= topics
    assert cfg[fx.PANEL_STATUS]["topicPath"] in topics
    _, sample = recording["topics"]["/spacearm/sample"][0]
    for pid in (fx.PANEL_ATT_ERR, fx.PANEL_EE_ERR):
        for path in cfg[pid]["paths"]:
            topic, _, field = path["value"].partition(".")
            assert topic in topics and field in sample


def test_target_entity_is_the_logged_reference(recording):
    samples = {m.log_time: s for m, s in recording["topics"]["/spacearm/sample"]}
    for message, obj in recording["topics"]["/spacearm/targets"][:10]:
        ent = next(e for e in obj["entities"] if e["id"] == "ee_target")
        pos = ent["spheres"][0]["pose"]["position"]
        row = samples[message.log_time]
        assert [pos[a] for a in "xyz"] == [row[f"ee_ref_{a}"] for a in "xyz"]


def test_view_reads_the_recording_back(recording):
    from spacearm.monitor.replay import load_run

    run = load_run(recording["path"])
    assert run.scene.data["root"] == "base_link"
    assert any(lk["visuals"] for lk in run.scene.data["links"].values())
    assert len(run.rows) > 100
