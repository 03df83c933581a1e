#!/usr/bin/env python3
"""Writes ROS 2 bags of a PNG frame sequence with independent writers.

The end-to-end test tests/rosbag.rs runs this with the virtual environment
that `make pyenv` builds (tests/scripts/requirements.txt), so the bags come
from the libraries other people record and convert with, not from our code:

- rosbag2 folders (metadata.yaml + storage) from the `rosbags` library's
  Writer, with mcap or sqlite3 storage and rosbag2's compression modes
  (zstd chunks in MCAP storage, or zstd per file or per message);
- lone .mcap files from the official `mcap-ros2-support` writer, with
  uncompressed, lz4 or zstd chunks.

Usage: write_bags.py FRAMES_DIR GT_CSV OUT_DIR CASE...
where CASE is NAME:LAYOUT:COMPRESSION:ENCODING
  LAYOUT       dir-mcap | dir-sqlite3 | split-mcap | split-sqlite3 | mcap
  COMPRESSION  none | zstd (MCAP chunks) | lz4 (MCAP chunks, layout mcap)
               | file | message (rosbag2 zstd modes, dir layouts)
  ENCODING     mono8 | rgb8 | bgr8 (sensor_msgs/msg/Image, rows padded)
               | png | jpeg (sensor_msgs/msg/CompressedImage)
               | rgb8-as-bgr8 (rgb8 pixels labelled bgr8: a negative control)
               | yuv422 (an encoding track does not read)
The bag for NAME is OUT_DIR/NAME (a folder, or NAME.mcap for layout mcap).
JPEG cases also write the JPEG frames they carry to OUT_DIR/NAME-jpeg/.

Header stamps are STAMP_BASE_S + the frame's t from gt.csv; the log time (the
bag's receive time) is 3 ms later, so a reader that takes the log time
instead of the header stamp is caught.
"""

import csv
import io
import sys
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer as McapRos2Writer
from PIL import Image as PilImage
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TOPIC = '/camera/image_raw'
STAMP_BASE_S = 1000
LOG_DELAY_NS = 3_000_000
# bytes of padding after each row of a raw image (step > width * channels),
# filled with a value that would show as a stripe if a reader ignored step
ROW_PAD = 10
PAD_VALUE = 0xA7

TS = get_typestore(Stores.ROS2_HUMBLE)


def frames(frames_dir, gt_csv):
    with open(gt_csv, newline='') as f:
        rows = list(csv.DictReader(f))
    pngs = sorted(Path(frames_dir).glob('*.png'))
    if len(pngs) != len(rows):
        sys.exit(f'{len(pngs)} PNG frames but {len(rows)} rows in {gt_csv}')
    for png, row in zip(pngs, rows):
        ns = STAMP_BASE_S * 1_000_000_000 + round(float(row['t']) * 1e9)
        yield png, ns


def colour(gray):
    """An RGB image whose OpenCV grey (0.299 R + 0.587 G + 0.114 B, 14-bit
    fixed point) is `gray` exactly, but whose channels differ on every
    other pixel (R = g + 1, B = g - 3), so a reader that swaps R and B gets a
    different grey image."""
    g = gray.astype(np.int16)
    checker = (np.indices(g.shape).sum(axis=0) % 2).astype(np.int16)
    r = np.clip(g + checker, 0, 255)
    b = np.clip(g - 3 * checker, 0, 255)
    return np.stack([r, g, b], axis=-1).astype(np.uint8)


def pixels(png, encoding):
    """(height, width, step, data) of a raw image message."""
    gray = np.asarray(PilImage.open(png).convert('L'))
    h, w = gray.shape
    if encoding == 'mono8':
        px = gray[:, :, None]
    elif encoding in ('rgb8', 'rgb8-as-bgr8'):
        px = colour(gray)
    elif encoding == 'bgr8':
        px = colour(gray)[:, :, ::-1]
    elif encoding == 'yuv422':
        px = np.stack([np.full_like(gray, 128), gray], axis=-1)
    else:
        raise ValueError(encoding)
    rows = px.reshape(h, -1)
    padded = np.full((h, rows.shape[1] + ROW_PAD), PAD_VALUE, dtype=np.uint8)
    padded[:, : rows.shape[1]] = rows
    return h, w, padded.shape[1], padded.tobytes()


def jpeg_bytes(png):
    out = io.BytesIO()
    PilImage.open(png).convert('L').save(out, format='JPEG', quality=90)
    return out.getvalue()


def message(png, ns, encoding, jpeg_dir):
    """(msgtype, fields) of one frame."""
    stamp = {'sec': ns // 1_000_000_000, 'nanosec': ns % 1_000_000_000}
    header = {'stamp': stamp, 'frame_id': 'camera'}
    if encoding in ('png', 'jpeg'):
        if encoding == 'png':
            data = png.read_bytes()
        else:
            data = jpeg_bytes(png)
            (jpeg_dir / (png.stem + '.jpg')).write_bytes(data)
        return 'sensor_msgs/msg/CompressedImage', {'header': header, 'format': encoding, 'data': data}
    h, w, step, data = pixels(png, encoding)
    label = 'bgr8' if encoding == 'rgb8-as-bgr8' else encoding
    fields = {'header': header, 'height': h, 'width': w, 'encoding': label, 'is_bigendian': 0, 'step': step, 'data': data}
    return 'sensor_msgs/msg/Image', fields


def rosbags_msg(msgtype, fields):
    """A rosbags message object from plain fields."""
    Time = TS.types['builtin_interfaces/msg/Time']
    Header = TS.types['std_msgs/msg/Header']
    h = fields['header']
    header = Header(stamp=Time(**h['stamp']), frame_id=h['frame_id'])
    rest = {k: v for k, v in fields.items() if k != 'header'}
    rest['data'] = np.frombuffer(bytes(rest['data']), dtype=np.uint8)
    return TS.types[msgtype](header=header, **rest)


def write_rosbags(path, storage, compression, items):
    """A rosbag2 folder by the rosbags library's Writer."""
    plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}[storage]
    writer = Writer(path, version=9 if storage == 'mcap' else 8, storage_plugin=plugin)
    mode = {'none': CompressionMode.NONE, 'zstd': CompressionMode.STORAGE, 'file': CompressionMode.FILE, 'message': CompressionMode.MESSAGE}[compression]
    if mode != CompressionMode.NONE:
        if mode == CompressionMode.STORAGE and storage != 'mcap':
            raise ValueError('zstd chunks are MCAP storage only')
        writer.set_compression(mode, CompressionFormat.ZSTD)
    with writer:
        conn = None
        for ns, msgtype, fields in items:
            if conn is None:
                conn = writer.add_connection(TOPIC, msgtype, typestore=TS)
            writer.write(conn, ns + LOG_DELAY_NS, TS.serialize_cdr(rosbags_msg(msgtype, fields), msgtype))


def write_split(path, storage, compression, items):
    """A rosbag2 folder of two storage files, as `ros2 bag record
    --max-bag-size` leaves it: the halves are written as two bags by rosbags,
    then the second's storage file is moved into the first folder and listed
    after it in metadata.yaml. The files are named _9 and _10, so the
    metadata's order is not their alphabetical order."""
    from ruamel.yaml import YAML

    half = len(items) // 2
    ext = {'mcap': '.mcap', 'sqlite3': '.db3'}[storage] + ('.zstd' if compression == 'file' else '')
    parts = [path.with_name(path.name + '-part1'), path.with_name(path.name + '-part2')]
    write_rosbags(parts[0], storage, compression, items[:half])
    write_rosbags(parts[1], storage, compression, items[half:])
    yaml = YAML(typ='safe')
    metas = [yaml.load((p / 'metadata.yaml').read_text()) for p in parts]
    names = [f'{path.name}_9{ext}', f'{path.name}_10{ext}']
    path.mkdir()
    for p, name in zip(parts, names):
        (p / (p.name + ext)).rename(path / name)
    info = metas[0]['rosbag2_bagfile_information']
    other = metas[1]['rosbag2_bagfile_information']
    info['relative_file_paths'] = names
    for f, name in zip(info['files'] + other['files'], names):
        f['path'] = name
    info['files'] = info['files'] + other['files']
    info['message_count'] += other['message_count']
    end = other['starting_time']['nanoseconds_since_epoch'] + other['duration']['nanoseconds']
    info['duration']['nanoseconds'] = end - info['starting_time']['nanoseconds_since_epoch']
    info['topics_with_message_count'][0]['message_count'] += other['topics_with_message_count'][0]['message_count']
    with open(path / 'metadata.yaml', 'w') as f:
        yaml.dump(metas[0], f)
    for p in parts:
        (p / 'metadata.yaml').unlink()
        p.rmdir()


def write_mcap_ros2(path, compression, items):
    """A lone .mcap by the official mcap-ros2-support writer."""
    kind = {'none': CompressionType.NONE, 'lz4': CompressionType.LZ4, 'zstd': CompressionType.ZSTD}[compression]
    with open(path, 'wb') as f:
        w = McapRos2Writer(f, chunk_size=256 * 1024, compression=kind)
        schemas = {}
        for seq, (ns, msgtype, fields) in enumerate(items):
            if msgtype not in schemas:
                msgdef, _ = TS.generate_msgdef(msgtype, ros_version=2)
                schemas[msgtype] = w.register_msgdef(msgtype, msgdef)
            w.write_message(TOPIC, schemas[msgtype], fields, log_time=ns + LOG_DELAY_NS, publish_time=ns, sequence=seq)
        w.finish()


def main():
    if len(sys.argv) < 5:
        sys.exit(__doc__)
    frames_dir, gt_csv, out = sys.argv[1], sys.argv[2], Path(sys.argv[3])
    out.mkdir(parents=True, exist_ok=True)
    for case in sys.argv[4:]:
        name, layout, compression, encoding = case.split(':')
        jpeg_dir = out / f'{name}-jpeg'
        if encoding == 'jpeg':
            jpeg_dir.mkdir()
        items = [(ns, *message(png, ns, encoding, jpeg_dir)) for png, ns in frames(frames_dir, gt_csv)]
        if layout == 'mcap':
            write_mcap_ros2(out / f'{name}.mcap', compression, items)
        elif layout.startswith('dir-'):
            write_rosbags(out / name, layout[4:], compression, items)
        elif layout.startswith('split-'):
            write_split(out / name, layout[6:], compression, items)
        else:
            sys.exit(f'unknown layout {layout}')


if __name__ == '__main__':
    main()
