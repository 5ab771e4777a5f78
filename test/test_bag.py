"""Bags without ROS processes: writing raw CDR through rosbags, reading back with both rosbags
AnyReader and the mcap reader (mcap-ros2-support decoder), errors, recovery after a kill."""

from __future__ import annotations

import json
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.records import DataEnd, Footer
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)

from origami_rc_ros.bag import (BAG_VERSION, BagDamagedError, BagExistsError,
                                BagIncompleteError, BagNotFoundError, BagReader, BagWriter,
                                ForeignFileError, bag_arrays, export_bag, header_stamp_ns,
                                project_typestore, recover_bag)
from origami_rc_ros.bag.reader import check_crcs
from origami_rc_ros.bag.types import interface_msg_dir

STORE = project_typestore()
T = QosTime(0, 0)
RELIABLE = Qos(QosHistory.KEEP_LAST, 1000, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
               T, T, QosLiveliness.AUTOMATIC, T, False)


def _stamp(t: float):
    Time = STORE.types['builtin_interfaces/msg/Time']
    sec = int(np.floor(t))
    return Time(sec=sec, nanosec=int(round((t - sec) * 1e9)))


def joint_state(k: int, dt: float = 1e-3) -> bytes:
    JS = STORE.types['sensor_msgs/msg/JointState']
    Header = STORE.types['std_msgs/msg/Header']
    msg = JS(header=Header(stamp=_stamp((k + 0.5) * dt), frame_id=''),
             name=['crease_000', 'crease_001'],
             position=np.array([1.0 + 1e-3 * k, 2.0], dtype=np.float64),
             velocity=np.array([0.5, -0.5], dtype=np.float64),
             effort=np.array([], dtype=np.float64))
    return bytes(STORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))


def output(k: int, z, closed=True, dt: float = 1e-3) -> bytes:
    RO = STORE.types['origami_rc_ros/msg/ReadoutOutput']
    Header = STORE.types['std_msgs/msg/Header']
    msg = RO(header=Header(stamp=_stamp((k + 0.5) * dt), frame_id=''), step=k,
             output=np.asarray(z, dtype=np.float64), reference=np.array([], dtype=np.float64),
             phase=float('nan'), closed_loop=closed, refused_messages=0)
    return bytes(STORE.serialize_cdr(msg, 'origami_rc_ros/msg/ReadoutOutput'))


def write_run(path: Path, n: int = 200) -> Path:
    with BagWriter(path) as bag:
        bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [RELIABLE])
        bag.add_topic('/origami/readout_output', 'origami_rc_ros/msg/ReadoutOutput', [RELIABLE])
        for k in range(n):
            bag.write('/joint_states',
                      header_stamp_ns('sensor_msgs/msg/JointState', joint_state(k)),
                      joint_state(k))
            bag.write('/origami/readout_output', int((k + 0.5) * 1e6),
                      output(k, [0.1 * k, -0.2 * k]))
    return path


def test_round_trip_rosbags_and_mcap_readers(tmp_path):
    bag = write_run(tmp_path / 'run', n=200)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == BAG_VERSION == 8 and meta['storage_identifier'] == 'mcap'
    assert meta['message_count'] == 400
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert 'reliability: 1' in topics['/joint_states']['topic_metadata']['offered_qos_profiles']
    # rosbags AnyReader, registering types from the definitions stored in the bag
    with AnyReader([bag]) as reader:
        seen = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                if c.topic == '/origami/readout_output']
    assert [m.step for m in seen] == list(range(200))
    assert np.array_equal(seen[7].output, [0.7000000000000001, -1.4000000000000001])
    # the mcap reader with the ROS 2 decoder, chunk CRCs checked
    (mcap_file,) = bag.glob('*.mcap')
    assert mcap_file.name == 'run_0.mcap'           # as rosbag2 names it
    with mcap_file.open('rb') as fh:
        reader = make_reader(fh, validate_crcs=True, decoder_factories=[DecoderFactory()])
        decoded = [(ch.topic, m.log_time, d) for _, ch, m, d in reader.iter_decoded_messages()]
        summary = reader.get_summary()
    js = [d for t, _, d in decoded if t == '/joint_states']
    assert (len(js) == 200 and js[5].position[0] == 1.005
            and js[5].name == ['crease_000', 'crease_001'])
    assert [lt for t, lt, _ in decoded if t == '/joint_states'][:2] == [500_000, 1_500_000]
    # rosbag2's channel metadata, zstd chunks, and every CRC written (the stream reader checks
    # the data-section CRC; the summary CRC is checked by BagReader below)
    for ch in summary.channels.values():
        assert ch.metadata['topic_type_hash'] == STORE.hash_rihs01(
            summary.schemas[ch.schema_id].name)
        assert 'reliability: 1' in ch.metadata['offered_qos_profiles']
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    with mcap_file.open('rb') as fh:
        records = list(StreamReader(fh, validate_crcs=True).records)
    data_end = next(r for r in records if isinstance(r, DataEnd))
    footer = next(r for r in records if isinstance(r, Footer))
    assert data_end.data_section_crc != 0 and footer.summary_crc != 0
    assert_rosbag2_layout(bag)
    # our reader: arrays and export
    with BagReader(bag) as reader:
        arrays = bag_arrays(reader)
    assert arrays['crease_angles']['position'].shape == (200, 2)
    assert np.array_equal(arrays['outputs']['step'], np.arange(200))
    files = export_bag(bag, tmp_path / 'export')
    assert {f.name for f in files} >= {'crease_angles.npz', 'crease_angles.csv', 'outputs.csv'}
    header = (tmp_path / 'export' / 'crease_angles.csv').read_text().splitlines()[0]
    assert header.startswith('t,position.crease_000,position.crease_001')


def assert_rosbag2_layout(bag: Path) -> None:
    """The layout rosbag2 Jazzy's MCAP storage plugin writes (rosbag2_storage_mcap
    mcap_storage.cpp, docs/RECORDING.md): profile ros2; one schema per type named
    pkg/msg/Type in ros2msg; channels named fully qualified, cdr, with offered_qos_profiles and
    topic_type_hash; a metadata record rosbag2 holding the bag's metadata; chunk and message
    indexes, statistics and summary offsets; the file <folder>_0.mcap.  Beyond rosbag2's
    defaults (no compression, no chunk CRC): zstd chunks and every CRC, read with them
    checked."""
    files = sorted(bag.glob('*.mcap'))
    assert [f.name for f in files] == [f'{bag.name}_0.mcap']
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['relative_file_paths'] == [files[0].name] and meta['version'] == 8
    with files[0].open('rb') as fh:
        reader = make_reader(fh, validate_crcs=True)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        n = sum(1 for _ in reader.iter_messages(log_time_order=False))
        (record,) = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
    assert n == meta['message_count'] == summary.statistics.message_count
    assert yaml.safe_load(record.metadata['serialized_metadata']) == meta
    names = [s.name for s in summary.schemas.values()]
    assert len(names) == len(set(names))
    for sch in summary.schemas.values():
        assert sch.encoding == 'ros2msg' and sch.name.count('/msg/') == 1, sch.name
    by_topic = {t['topic_metadata']['name']: t['topic_metadata']
                for t in meta['topics_with_message_count']}
    for ch in summary.channels.values():
        assert ch.topic.startswith('/') and ch.message_encoding == 'cdr', ch.topic
        assert set(ch.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert ch.metadata['topic_type_hash'].startswith('RIHS01_')
        assert ch.metadata['topic_type_hash'] == by_topic[ch.topic]['type_description_hash']
        assert summary.schemas[ch.schema_id].name == by_topic[ch.topic]['type']
    assert summary.chunk_indexes and all(c.message_index_offsets for c in summary.chunk_indexes)
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    check_crcs(files[0])              # footer, summary and data-section CRCs, all nonzero


def test_bag_types_hash_like_rosidl():
    """The definitions written into bags hash (RIHS01) as the rosidl build hashed them."""
    share = interface_msg_dir()
    for f in sorted(share.glob('*.json')):
        want = json.loads(f.read_text())['type_hashes'][0]['hash_string']
        assert STORE.hash_rihs01(f'origami_rc_ros/msg/{f.stem}') == want, f.stem


def test_bad_paths_give_clear_errors(tmp_path, cli):
    with pytest.raises(BagNotFoundError, match='does not exist'):
        BagReader(tmp_path / 'nothing')
    text = tmp_path / 'notes.txt'
    text.write_text('hello')
    with pytest.raises(ForeignFileError, match='not an MCAP file'):
        BagReader(text)
    (tmp_path / 'empty').mkdir()
    with pytest.raises(ForeignFileError, match='not a rosbag2 bag'):
        BagReader(tmp_path / 'empty')
    bag = write_run(tmp_path / 'run', n=50)
    with pytest.raises(BagExistsError, match='exists'):
        BagWriter(bag)
    (mcap_file,) = bag.glob('*.mcap')
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(mcap_file.read_bytes()[:-200])
    with pytest.raises(BagIncompleteError, match='bag recover'):
        BagReader(cut)
    for target, words in ((tmp_path / 'nothing', 'does not exist'), (text, 'not an MCAP file'),
                          (cut, 'was not closed')):
        code, out, err = cli(['bag', 'info', target])
        assert code == 2 and words in err and 'Traceback' not in err, err


def test_killed_writer_recovers_all_flushed_data(tmp_path):
    """A writer that never closes (the state SIGKILL leaves): no metadata.yaml, no summary.
    Everything flushed is recovered into a complete bag that both readers read."""
    path = tmp_path / 'killed'
    bag = BagWriter(path, flush_period=1e-6)      # flush at every write
    bag.open()
    bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [RELIABLE])
    for k in range(300):
        bag.write('/joint_states', int((k + 0.5) * 1e6), joint_state(k))
    snapshot = tmp_path / 'snapshot'
    shutil.copytree(path, snapshot)               # what is on disk at the kill
    bag.close()
    with pytest.raises(BagIncompleteError):
        BagReader(snapshot)
    rep = recover_bag(snapshot)
    assert rep['messages'] >= 299 and rep['topics'] == ['/joint_states']
    with AnyReader([Path(rep['output'])]) as reader:
        steps = [round(reader.deserialize(raw, c.msgtype).position[0] * 1000 - 1000)
                 for c, _, raw in reader.messages()]
    assert steps == list(range(rep['messages']))
    (rec_file,) = Path(rep['output']).glob('*.mcap')
    with rec_file.open('rb') as fh:
        n = sum(1 for _ in make_reader(fh, decoder_factories=[DecoderFactory()])
                .iter_decoded_messages())
    assert n == rep['messages']
    assert snapshot.exists() and not (snapshot / 'metadata.yaml').exists()   # source untouched


@pytest.mark.slow
def test_bag_commands(tmp_path, cli):
    bag = write_run(tmp_path / 'run', n=100)
    code, out, err = cli(['bag', 'info', bag, '--json', tmp_path / 'info.json'])
    assert code == 0 and 'joint_states' in out and '100' in out, err
    info = json.loads((tmp_path / 'info.json').read_text())
    assert {t['topic']: t['count'] for t in info['topics']} == {'/joint_states': 100,
                                                               '/origami/readout_output': 100}
    assert abs(info['duration_s'] - 0.099) < 1e-9
    code, out, err = cli(['bag', 'plot', bag, '--out', tmp_path / 'run.png'])
    assert code == 0 and (tmp_path / 'run.png').stat().st_size > 10_000, err
    code, out, err = cli(['bag', 'export', bag, '--out-dir', tmp_path / 'x', '--no-csv'])
    assert code == 0 and not list((tmp_path / 'x').glob('*.csv'))
    code, out, err = cli(['bag', 'recover', bag, '--out', tmp_path / 'copy'])
    assert code == 0 and 'recovered 200 messages' in out, err
    code, out, err = cli(['bag', 'recover', bag, '--out', tmp_path / 'copy'])
    assert code == 2 and 'exists' in err


def test_a_magic_only_or_damaged_file_is_one_clear_error(tmp_path, cli):
    """A file holding only the MCAP magic passed as closed and gave a TypeError traceback in
    bag info, export and the player; `bag recover` of a bag with a flipped header exited 0
    with an empty bag whose duration was -9223372036.855 s (issue 14)."""
    from origami_rc_ros.bag import BagError, recover_bag
    magic = tmp_path / 'magic.mcap'
    magic.write_bytes(b'\x89MCAP0\r\n')
    with pytest.raises(BagIncompleteError, match='too few for a closed MCAP file'):
        BagReader(magic)
    for args in (['bag', 'info', magic], ['bag', 'export', magic, '--out-dir', tmp_path / 'x']):
        code, _, err = cli(args)
        assert code == 2 and 'too few' in err and 'Traceback' not in err, err
    with pytest.raises(BagError, match='nothing to recover'):
        recover_bag(magic)
    assert not (tmp_path / 'magic.mcap.recovered').exists()


def write_chunked(path: Path, n: int = 1000, per_chunk: int = 100) -> Path:
    """A closed bag of n joint states and n outputs in chunks of per_chunk steps."""
    with BagWriter(path) as bag:
        bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [RELIABLE])
        bag.add_topic('/origami/readout_output', 'origami_rc_ros/msg/ReadoutOutput', [RELIABLE])
        for k in range(n):
            bag.write('/joint_states', int((k + 0.5) * 1e6), joint_state(k))
            bag.write('/origami/readout_output', int((k + 0.5) * 1e6), output(k, [0.1 * k]))
            if (k + 1) % per_chunk == 0:
                bag.flush()
    return path


def _all_messages(bag: Path) -> list[tuple[str, int, bytes]]:
    (f,) = bag.glob('*.mcap')
    with f.open('rb') as fh:
        return [(ch.topic, m.log_time, m.data) for _, ch, m in
                make_reader(fh, validate_crcs=True).iter_messages(log_time_order=False)]


def _chunk_offsets(f: Path) -> list:
    with f.open('rb') as fh:
        return sorted(make_reader(fh).get_summary().chunk_indexes,
                      key=lambda c: c.chunk_start_offset)


DAMAGES = ['truncated', 'header', 'chunk', 'summary', 'message_index']


@pytest.mark.parametrize('damage', DAMAGES)
def test_a_damaged_bag_is_one_error_and_an_exact_recovery(tmp_path, cli, damage):
    """Bytes altered anywhere: reading is a one-line error naming the damaged part (never a
    traceback, never an altered message); `bag recover` keeps exactly the messages whose CRC
    checks out, bit-equal, and reports exactly what it dropped.  At filing a bag with bytes
    flipped mid-file was "completely" recovered with 98 messages dropped and 7 altered, and a
    flipped header gave an empty bag."""
    bag = write_chunked(tmp_path / 'run')
    original = _all_messages(bag)
    (f,) = bag.glob('*.mcap')
    data = bytearray(f.read_bytes())
    chunks = _chunk_offsets(f)
    third = chunks[3]
    expect_lost: int | None = 0
    if damage == 'truncated':                   # a kill in the middle of chunk 3
        data = data[:third.chunk_start_offset + third.chunk_length // 2]
        expect_lost = None                     # what the cut held is not known
        kept = [m for m in original if m[1] < third.message_start_time]
        error = 'was not closed'
    elif damage == 'header':
        data[9:40] = bytes(b ^ 0xFF for b in data[9:40])
        kept, error = original, 'data-section CRC'
    elif damage == 'chunk':                     # one bit in chunk 3's compressed messages
        data[third.chunk_start_offset + third.chunk_length // 2] ^= 0x10
        kept = [m for m in original
                if not third.message_start_time <= m[1] <= third.message_end_time]
        expect_lost = len(original) - len(kept)
        error = 'data-section CRC'
    elif damage == 'summary':
        with f.open('rb') as fh:
            fh.seek(-8 - 29, 2)
            summary_start = struct.unpack('<BQQQI', fh.read(29))[2]
        data[summary_start + 40] ^= 0x01
        kept, error = original, 'summary CRC'
    else:                                       # the message index after chunk 3
        at = third.chunk_start_offset + third.chunk_length + 12
        data[at] ^= 0x04
        kept, error = original, 'data-section CRC'
    f.write_bytes(bytes(data))
    with pytest.raises((BagDamagedError, BagIncompleteError), match=error):
        BagReader(bag)
    code, _, err = cli(['bag', 'info', bag])
    assert code == 2 and error in err and 'Traceback' not in err and err.count('\n') == 1, err
    code, out, err = cli(['bag', 'recover', bag, '--json', tmp_path / 'rep.json'])
    assert code == 0 and 'Traceback' not in err, err
    rep = json.loads((tmp_path / 'rep.json').read_text())
    recovered = _all_messages(Path(rep['output']))
    assert recovered == kept                    # nothing altered, nothing else lost
    assert rep['messages'] == len(kept) and rep['messages_lost'] == expect_lost
    assert rep['complete'] is False
    if damage == 'chunk':
        (dropped,) = rep['dropped_chunks']
        assert dropped['offset'] == third.chunk_start_offset
        assert dropped['messages'] == {'/joint_states': 100, '/origami/readout_output': 100}
        assert 'CRC' in dropped['reason'] and 'dropped 200 messages' in out, out
    if damage == 'truncated':
        assert rep['skipped'][-1]['reason'].startswith('the file ends inside a record')
        assert 'unknown' in out, out
    if damage == 'summary':
        assert rep['files'][0]['summary'] == 'mismatch' and not rep['dropped_chunks']
    if damage in ('header', 'message_index'):
        assert rep['files'][0]['data_crc'] == 'mismatch'


def test_an_intact_bag_recovers_complete(tmp_path):
    bag = write_chunked(tmp_path / 'run', n=300)
    rep = recover_bag(bag)
    assert rep['complete'] and rep['messages_lost'] == 0 and rep['messages'] == 600
    assert _all_messages(Path(rep['output'])) == _all_messages(bag)
    files = rep['files'][0]
    assert (files['data_crc'], files['summary'], files['chunks_unverified']) == ('ok', 'ok', 0)


def test_stamped_types_are_logged_at_their_stamp():
    """Every type whose payload starts with a stamp (a Header or a Time) is found from its
    definition: PoseStamped and CrawlerState were missing from a hand-kept list and were
    logged at the latest /clock."""
    from origami_rc_ros.bag.writer import header_stamp_ns, stamped_first
    for t in ('geometry_msgs/msg/PoseStamped', 'origami_rc_ros/msg/CrawlerState',
              'sensor_msgs/msg/JointState', 'rosgraph_msgs/msg/Clock',
              'origami_rc_ros/msg/ReadoutOutput'):
        assert stamped_first(t), t
    for t in ('std_msgs/msg/Float64MultiArray', 'visualization_msgs/msg/MarkerArray'):
        assert not stamped_first(t), t
    assert header_stamp_ns('origami_rc_ros/msg/ReadoutOutput', output(7, [1.0])) == 7_500_000


def test_the_file_is_named_as_rosbag2_names_it(tmp_path):
    """rosbag2 writes <folder>_0.mcap (at filing: crawl.mcap.mcap for a folder crawl.mcap);
    metadata.yaml names the renamed file and other readers open the bag."""
    bag = write_run(tmp_path / 'crawl.mcap', n=20)
    assert sorted(f.name for f in bag.iterdir()) == ['crawl.mcap_0.mcap', 'metadata.yaml']
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == ['crawl.mcap_0.mcap']
    assert [f['path'] for f in info['files']] == ['crawl.mcap_0.mcap']
    with AnyReader([bag]) as reader:
        assert sum(c.msgcount for c in reader.connections) == 40
    with BagReader(bag) as reader:
        assert reader.message_count == 40


def test_log_times_follow_the_sim_time_of_each_message():
    from origami_rc_ros.bag.writer import LogTimes
    times = LogTimes('crease_position_controller/commands', 1e-3)
    assert times('joint_states', 'sensor_msgs/msg/JointState', joint_state(4)) == 4_500_000
    cmd = b'\x00\x01\x00\x00' + bytes(12)
    assert [times('crease_position_controller/commands', 'std_msgs/msg/Float64MultiArray',
                  cmd) for _ in range(3)] == [0, 1_000_000, 2_000_000]       # step n: n dt
    assert times('origami/sheet_markers', 'visualization_msgs/msg/MarkerArray', cmd) == 4_500_000
    free = LogTimes()                 # no lockstep: commands at the newest stamp
    free('joint_states', 'sensor_msgs/msg/JointState', joint_state(9))
    assert free('crease_position_controller/commands', 'std_msgs/msg/Float64MultiArray',
                cmd) == 9_500_000


def evil_bag(tmp_path: Path, topic: str) -> tuple[Path, Path]:
    """A bag (written by rosbags' own writer) whose ``topic`` is of type evilpkg/msg/Foo, and
    an evilpkg/ package in tmp_path that creates the returned marker file when imported."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg('string data', 'evilpkg/msg/Foo'))
    bag = tmp_path / 'evil'
    with Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection(topic, 'evilpkg/msg/Foo', typestore=store)
        w.write(conn, 1000, store.serialize_cdr(store.types['evilpkg/msg/Foo'](data='x'),
                                                'evilpkg/msg/Foo'))
    marker = tmp_path / 'pwned'
    (tmp_path / 'evilpkg' / 'msg').mkdir(parents=True)
    (tmp_path / 'evilpkg' / '__init__.py').write_text(f'open({str(marker)!r}, "w").close()\n')
    (tmp_path / 'evilpkg' / 'msg' / '__init__.py').write_text('class Foo: pass\n')
    return bag, marker


def test_reading_a_bag_never_imports_what_it_names(tmp_path, cli, monkeypatch):
    """A bag whose /joint_states are of type evilpkg/msg/Foo, with an evilpkg/ package on the
    path that writes a marker when imported: bag info, export and plot read only the
    definitions stored in the bag (export and plot refuse the foreign type in one line), and
    the package's code never runs.  (The player's refusal is tested over DDS in
    test_recording.py.)"""
    bag, marker = evil_bag(tmp_path, '/joint_states')
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    code, out, err = cli(['bag', 'info', bag])
    assert code == 0 and 'evilpkg/msg/Foo' in out, err
    with BagReader(bag) as reader:                       # decoded from the stored definition
        (msg,) = [m for _, _, m in reader.messages()]
    assert msg.data == 'x'
    for args in (['bag', 'export', bag, '--out-dir', tmp_path / 'x'],
                 ['bag', 'plot', bag, '--out', tmp_path / 'p.png']):
        code, _, err = cli(args)
        assert code == 2 and 'is of type evilpkg/msg/Foo' in err, err
        assert 'Traceback' not in err and err.count('\n') == 1, err
    assert not marker.exists()
