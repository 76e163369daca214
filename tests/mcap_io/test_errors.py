"""Clear BagErrors for everything that is no readable bag; damaged bags read as far as they go."""

import os
import shutil

from mcap.reader import make_reader
import pytest
from rclpy.serialization import serialize_message

from nidm_ros.mcap_io import (
    BagError,
    BagNotFoundError,
    BagReader,
    BagWriter,
    CorruptBagError,
    NotABagError,
    read_bag,
    UnsupportedBagError,
)
from tests.mcap_io.helpers import BASE_TIME_NS, scene


@pytest.fixture
def small_bag(tmp_path):
    with BagWriter(tmp_path / 'small', chunk_size=512) as bag:
        for step in range(40):
            bag.write('/traffic/scene', serialize_message(scene(0, step)), BASE_TIME_NS + step * 1000,
                      type_name='nidm_msgs/msg/TrafficScene')
    return tmp_path / 'small'


def test_missing_path(tmp_path):
    with pytest.raises(BagNotFoundError, match='no bag at .*nothing: no such file or folder'):
        BagReader(tmp_path / 'nothing')


@pytest.mark.parametrize(('name', 'content', 'message'), [
    ('empty.mcap', b'', 'is empty'),
    ('random.mcap', os.urandom(4096), 'is not an MCAP file'),
    ('notes.txt', b'hello, this is no bag\n', 'is not an MCAP file'),
])
def test_files_that_are_no_bag(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(NotABagError, match=message):
        BagReader(path)
    with pytest.raises(BagError):
        list(read_bag(path))


def test_folders_that_are_no_bag(tmp_path):
    (tmp_path / 'empty').mkdir()
    with pytest.raises(NotABagError, match='no metadata.yaml and no .mcap file'):
        BagReader(tmp_path / 'empty')
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'junk_0.mcap').write_bytes(os.urandom(100))
    with pytest.raises(NotABagError, match='not a readable bag.*not an MCAP file'):
        BagReader(tmp_path / 'junk')


def test_sqlite_bags_are_unsupported(tmp_path):
    (tmp_path / 'old.db3').write_bytes(b'SQLite format 3\x00')
    with pytest.raises(UnsupportedBagError, match='sqlite3'):
        BagReader(tmp_path / 'old.db3')
    (tmp_path / 'old').mkdir()
    (tmp_path / 'old' / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n')
    with pytest.raises(UnsupportedBagError, match="storage 'sqlite3'"):
        BagReader(tmp_path / 'old')


def test_garbage_metadata_is_reported_and_rebuilt(small_bag):
    (small_bag / 'metadata.yaml').write_text(':: not yaml [')
    bag = BagReader(small_bag)
    assert bag.message_count == 40 and not bag.truncated and not bag.complete
    assert any('metadata.yaml is not valid rosbag2 metadata' in p for p in bag.problems)
    (small_bag / 'metadata.yaml').unlink()
    bag = BagReader(small_bag)
    assert bag.message_count == 40 and bag.expected_message_count is None
    assert any('no readable metadata.yaml' in p for p in bag.problems)


def test_metadata_naming_missing_files(small_bag):
    os.replace(small_bag / 'small_0.mcap', small_bag / 'moved.mcap')
    with pytest.raises(CorruptBagError, match='lists small_0.mcap, none of which exists'):
        BagReader(small_bag)


def chunk_offsets(path):
    with open(path, 'rb') as handle:
        return [c.chunk_start_offset for c in make_reader(handle).get_summary().chunk_indexes]


def test_corrupt_chunk_in_a_complete_file(small_bag):
    path = small_bag / 'small_0.mcap'
    middle = chunk_offsets(path)[5]
    data = bytearray(path.read_bytes())
    data[middle + 60:middle + 76] = bytes(16)  # inside the compressed records
    path.write_bytes(bytes(data))
    bag = BagReader(small_bag)  # indexed from the summary, which is intact
    with pytest.raises(CorruptBagError, match=f'small_0.mcap: the chunk at byte {middle} is corrupt'):
        list(bag)
    # the same damage in a file without summary: read up to the damaged chunk, then stop
    path.write_bytes(bytes(data[:chunk_offsets_end(data)]))
    bag = BagReader(path)
    assert bag.truncated and 0 < bag.message_count < 40
    assert any(f'chunk record at byte {middle} is corrupt' in p for p in bag.problems), bag.problems
    assert len(list(bag)) == bag.message_count


def chunk_offsets_end(data: bytes) -> int:
    """Where the data section ends (the DataEnd record): a file cut there has every chunk, no summary."""
    position = 8
    while data[position] != 0x0F:  # DataEnd opcode
        position += 9 + int.from_bytes(data[position + 1:position + 9], 'little')
    return position


def test_every_cut_of_a_file_reads_a_prefix(small_bag, tmp_path):
    """Cut a complete file at many offsets: never a crash, always a prefix, more data more messages."""
    full = (small_bag / 'small_0.mcap').read_bytes()
    cut = tmp_path / 'cut.mcap'
    previous = 0
    for size in list(range(1, len(full), 97)) + [len(full)]:
        cut.write_bytes(full[:size])
        bag = BagReader(cut)
        steps = [m.log_time_ns for m in bag]
        assert steps == [BASE_TIME_NS + 1000 * i for i in range(len(steps))]
        assert bag.message_count == len(steps) >= previous
        assert bag.truncated == (size < len(full)) or bag.message_count == 40
        previous = len(steps)
    assert previous == 40 and not bag.truncated and bag.complete


def test_cut_file_in_a_folder_with_final_metadata(small_bag):
    path = small_bag / 'small_0.mcap'
    path.write_bytes(path.read_bytes()[: chunk_offsets(path)[6] + 20])
    bag = BagReader(small_bag)
    assert bag.truncated and bag.expected_message_count == 40 and 0 < bag.message_count < 40
    assert any('counts 40 messages' in p for p in bag.problems)


def test_copy_of_a_bag_is_read_through_its_metadata_file(small_bag, tmp_path):
    shutil.copytree(small_bag, tmp_path / 'copy')
    assert BagReader(tmp_path / 'copy' / 'metadata.yaml').message_count == 40


def test_a_damaged_header_is_refused_as_rosbags_refuses_it(small_bag, capsys):
    """Inverting bytes 8-40 (the Header record after the magic) went unnoticed: the summary at the end was intact."""
    from rosbags.highlevel import AnyReader, AnyReaderError

    from nidm_ros.mcap_io.__main__ import main

    path = small_bag / 'small_0.mcap'
    data = bytearray(path.read_bytes())
    data[8:40] = bytes(b ^ 0xFF for b in data[8:40])
    path.write_bytes(bytes(data))
    with pytest.raises(AnyReaderError):  # the independent reader
        with AnyReader([small_bag]) as reader:
            list(reader.messages())
    with pytest.raises(CorruptBagError, match='damaged MCAP header'):
        BagReader(small_bag)
    assert main(['info', str(small_bag)]) == 2
    assert 'damaged MCAP header' in capsys.readouterr().err


def test_a_type_that_disagrees_with_the_stored_schema_is_reported(small_bag):
    metadata = small_bag / 'metadata.yaml'
    metadata.write_text(metadata.read_text().replace('nidm_msgs/msg/TrafficScene', 'std_msgs/msg/String'))
    bag = BagReader(small_bag)
    assert bag.topics['/traffic/scene'].type_name == 'nidm_msgs/msg/TrafficScene'
    assert any('says /traffic/scene is std_msgs/msg/String' in p for p in bag.problems), bag.problems


def test_validate_reads_every_chunk_before_anything_is_used(small_bag):
    assert BagReader(small_bag).validate() == 40
    path = small_bag / 'small_0.mcap'
    data = bytearray(path.read_bytes())
    last = chunk_offsets(path)[-1]
    data[last + 40:last + 60] = bytes(b ^ 0xFF for b in data[last + 40:last + 60])  # the very last chunk
    path.write_bytes(bytes(data))
    with pytest.raises(CorruptBagError, match='is corrupt'):
        BagReader(small_bag).validate()
