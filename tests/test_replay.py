"""`tsrsim replay --verify` fails on what it should find (issue 10, item 3): a logged state
that the replay does not reproduce (beyond a default tolerance of 0), and an embedded scenario
that does not compile to the embedded model.

The altered logs are copies of a real run rewritten record by record with the ``mcap``
library's Writer (nothing of tsrsim's writer), with one attachment or one message changed.
"""
from __future__ import annotations

import json

import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from tsrsim.cli import main
from tsrsim.io.log import read_log

STEP = 100  # the altered state message (t = 0.5 s at the 5 ms control period)


def rewrite(src, dst, *, attachment=None, message=None):
    """Copy the MCAP ``src`` to ``dst``; ``attachment(name, data) -> data`` and
    ``message(topic, index, data) -> data`` may change what is copied."""
    with open(src, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        attachments = [(a.name, a.media_type, a.log_time, a.create_time, a.data) for a in reader.iter_attachments()]
        metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        records = list(reader.iter_messages(log_time_order=False))
    with open(dst, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start(profile=header.profile, library="tests/test_replay.py")
        for name, data in metadata:
            w.add_metadata(name, data)
        for name, media, log_time, create_time, data in attachments:
            if attachment is not None:
                data = attachment(name, data)
            w.add_attachment(create_time=create_time, log_time=log_time, name=name, media_type=media, data=data)
        schema_ids, channel_ids, counts = {}, {}, {}
        for sid, s in summary.schemas.items():
            schema_ids[sid] = w.register_schema(s.name, s.encoding, s.data)
        for cid, c in summary.channels.items():
            channel_ids[cid] = w.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0),
                                                  dict(c.metadata))
        for _, channel, msg in records:
            i = counts.get(channel.topic, 0)
            counts[channel.topic] = i + 1
            data = msg.data if message is None else message(channel.topic, i, msg.data,
                                                             summary.schemas.get(channel.schema_id))
            w.add_message(channel_ids[channel.id], msg.log_time, data, msg.publish_time, msg.sequence)
        w.finish()
    return dst


def _edit_scenario(change):
    def edit(name, data):
        if name != "scenario.yaml":
            return data
        doc = yaml.safe_load(data)
        change(doc)
        return yaml.safe_dump(doc, sort_keys=False).encode()
    return edit


def _perturb_state(topic_wanted, coord, delta, step=STEP):
    def edit(topic, i, data, schema):
        if topic != topic_wanted or i != step:
            return data
        part, key = coord.split(".", 1)
        if schema.encoding == "protobuf":  # with Google's protobuf runtime
            from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

            pool = descriptor_pool.DescriptorPool()
            for fdp in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                pool.Add(fdp)
            msg = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name)).FromString(data)
            field = getattr(msg, part)
            if hasattr(field, "DESCRIPTOR"):
                setattr(field, key, getattr(field, key) + delta if delta == delta else float("nan"))
            else:
                field[int(key)] = field[int(key)] + delta if delta == delta else float("nan")
            return msg.SerializeToString()
        msg = json.loads(data)
        if isinstance(msg[part], dict):
            msg[part][key] = msg[part][key] + delta if delta == delta else float("nan")
        else:
            msg[part][int(key)] = msg[part][int(key)] + delta if delta == delta else float("nan")
        return json.dumps(msg).encode()
    return edit


@pytest.fixture(scope="module")
def detumble_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay") / "detumble.mcap"
    assert main(["run", "detumble", "--duration", "1", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def tsr_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay") / "vbar.mcap"
    assert main(["run", "vbar_capture", "--duration", "0.2", "--out", str(out), "--quiet"]) == 0
    return out


def _verify(capsys, *argv):
    rc = main(["replay", *map(str, argv)])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_a_faithful_copy_verifies_with_the_default_tolerance(detumble_log, tmp_path, capsys):
    """The control: the log, and its record-by-record copy, verify (exit 0, difference 0)."""
    for log in (detumble_log, rewrite(detumble_log, tmp_path / "copy.mcap")):
        rc, out, err = _verify(capsys, log, "--verify", "--json")
        rep = json.loads(out)
        assert rc == 0, err
        assert rep["max_abs_state_diff"] == 0.0 and rep["model_differences"] == [] and rep["verified"]
        assert rep["steps_compared"] == rep["steps_logged"] == 201


@pytest.mark.parametrize("delta", [1e-9, 1e-14], ids=["1e-9", "1e-14"])
def test_a_perturbed_state_fails_verify(detumble_log, tmp_path, capsys, delta):
    bad = rewrite(detumble_log, tmp_path / "bad.mcap", message=_perturb_state("/dual_arm/state", "qd.a2", delta))
    rc, out, err = _verify(capsys, bad, "--verify")
    assert rc == 1, (out, err)
    assert "qd.a2" in err and "t = 0.5 s" in err, err
    rep_line = [line for line in err.splitlines() if "replay differs by" in line]
    assert rep_line, err
    got = float(rep_line[0].split("replay differs by ")[1].split()[0])
    assert got == pytest.approx(delta, rel=1e-2)  # the perturbation, up to the rounding of the logged value (ulp 6e-17)


def test_tolerance_overrides_the_default(detumble_log, tmp_path, capsys):
    bad = rewrite(detumble_log, tmp_path / "bad.mcap", message=_perturb_state("/dual_arm/state", "q.b1", 1e-9))
    assert _verify(capsys, bad, "--verify", "--tolerance", "1e-6")[0] == 0
    assert _verify(capsys, bad, "--verify", "--tolerance", "1e-10")[0] == 1
    assert _verify(capsys, bad, "--tolerance", "1e-10")[0] == 1  # --tolerance implies --verify


def test_a_non_finite_state_counts_as_an_infinite_difference():
    """A NaN where the other side has a number must fail any tolerance (np.nanmax ignored it).
    (The log's JSON cannot hold a NaN; the replayed side can.)"""
    import numpy as np

    from tsrsim.analysis.replay import _state_diff

    ref = np.array([[1.0, 2.0, np.nan, np.inf]])
    got = np.array([[np.nan, 2.0, np.nan, np.inf]])
    np.testing.assert_array_equal(_state_diff(ref, got), [[np.inf, 0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(_state_diff(got, ref), [[np.inf, 0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(_state_diff(np.array([[np.inf]]), np.array([[-np.inf]])), [[np.inf]])


def test_scenario_that_does_not_give_the_model_fails_verify(detumble_log, tmp_path, capsys):
    """The embedded scenario says 150 kg; the embedded model has the 200 kg it was run with."""
    def lighter(doc):
        doc["dual_arm"]["target"]["mass_kg"] = 150.0

    bad = rewrite(detumble_log, tmp_path / "mass.mcap", attachment=_edit_scenario(lighter))
    rc, out, err = _verify(capsys, bad, "--verify")
    assert rc == 1, (out, err)
    assert "body_mass of body 'target'" in err and "gives 150" in err and "has 200" in err, err
    rc, out, err = _verify(capsys, bad)  # without --verify: reported, not failed
    assert rc == 0 and "warning: model: body_mass of body 'target'" in err


def test_tsr_scenario_that_does_not_give_the_model_fails_verify(tsr_log, tmp_path, capsys):
    rc, out, err = _verify(capsys, tsr_log, "--verify")
    assert rc == 0, err

    def heavier_gripper(doc):
        doc["tsr"]["gripper"]["mass_kg"] = 21.0

    bad = rewrite(tsr_log, tmp_path / "gripper.mcap", attachment=_edit_scenario(heavier_gripper))
    rc, out, err = _verify(capsys, bad, "--verify")
    first = [line for line in err.splitlines() if "verify failed" in line][0]
    assert "body_mass of body 'gripper'" in first, err  # the scenario's key is reported first
    given, has = (float(first.split(word)[1].split(",")[0].split()[0]) for word in ("gives ", "has "))
    assert rc == 1 and given - has == pytest.approx(1.0, abs=1e-12), err  # 21 kg against 20 kg


def test_tsr_perturbed_state_fails_verify(tsr_log, tmp_path, capsys):
    bad = rewrite(tsr_log, tmp_path / "s.mcap", message=_perturb_state("/tsr/state", "q.3", 1e-12, step=10))
    rc, _, err = _verify(capsys, bad, "--verify")
    assert rc == 1 and "t = 0.1 s" in err, err


def test_log_with_both_system_sections_replays(detumble_log, tmp_path, capsys):
    """Logs written before the other system's section was left out of scenario.yaml: a default
    section is dropped; one that is not is an error naming its key (exit 2)."""
    from tsrsim.scenario.typed import to_data
    from tsrsim.systems.tsr.config import TSRConfig

    def with_tsr(doc):
        doc["tsr"] = to_data(TSRConfig())

    old = rewrite(detumble_log, tmp_path / "old.mcap", attachment=_edit_scenario(with_tsr))
    assert "tsr" in yaml.safe_load(read_log(old).attachments["scenario.yaml"])
    assert _verify(capsys, old, "--verify")[0] == 0

    def with_mujoco_contact(doc):
        with_tsr(doc)
        doc["tsr"]["contact"]["model"] = "mujoco"

    odd = rewrite(detumble_log, tmp_path / "odd.mcap", attachment=_edit_scenario(with_mujoco_contact))
    rc, _, err = _verify(capsys, odd, "--verify")
    assert rc == 2 and "key 'tsr." in err and "applies to system 'tsr'" in err, err


def test_new_logs_embed_only_their_systems_section(detumble_log, tsr_log):
    assert "tsr" not in yaml.safe_load(read_log(detumble_log).attachments["scenario.yaml"])
    doc = yaml.safe_load(read_log(tsr_log).attachments["scenario.yaml"])
    assert "dual_arm" not in doc and "tsr" in doc
