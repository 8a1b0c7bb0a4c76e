#!/usr/bin/env python3
"""Camera frames onto Omni's `sense/image`, from a GStreamer pipeline, on stock Zenoh.

The RB5's main camera (Qualcomm's qtiqmmfsrc), as grey 640 x 480 at 10 frames a second:

    python3 camera_to_zenoh.py --robot rb5-01 \
      --pipeline 'qtiqmmfsrc camera=0 ! video/x-raw,format=NV12,width=640,height=480,framerate=10/1 ! videoconvert ! video/x-raw,format=GRAY8'

A USB camera: --pipeline 'v4l2src device=/dev/video0 ! video/x-raw,width=640,height=480 !
videoconvert ! video/x-raw,format=GRAY8'. Needs python3-gi (GStreamer) and `pip install
eclipse-zenoh`. The frame layout is protocol/WIRE.md's ("Camera frames"); `pack` below is
checked against the Rust encoder by tests/tests/tags.rs.
"""

import argparse
import struct
import time

MAGIC = b"OIMG"
VERSION = 1
GRAY8, YUYV = 0, 1
ENCODING = "application/x-omni-image;omni.Image/1"


def pack(seq, stamp_ns, capture_ns, width, height, pixels, fmt=GRAY8):
    """One sense/image payload: the 40-byte header, then the pixels, rows packed."""
    bpp = 2 if fmt == YUYV else 1
    if len(pixels) != width * height * bpp:
        raise ValueError(f"{width} x {height} px needs {width * height * bpp} bytes, got {len(pixels)}")
    return struct.pack("<4sBBHQQQII", MAGIC, VERSION, fmt, 0, seq, stamp_ns, capture_ns, width, height) + bytes(pixels)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="robot")
    ap.add_argument("--pipeline", required=True, help="a GStreamer pipeline ending in GRAY8 raw video")
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447")
    ap.add_argument("--user", help="the Zenoh user (detector on the robot)")
    ap.add_argument("--password")
    args = ap.parse_args()

    import gi  # only here: pack() needs neither GStreamer nor Zenoh
    gi.require_version("Gst", "1.0")
    from gi.repository import Gst
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{args.connect}"]')
    if args.user:
        conf.insert_json5("transport/auth/usrpwd/user", f'"{args.user}"')
        conf.insert_json5("transport/auth/usrpwd/password", f'"{args.password}"')
    session = zenoh.open(conf)
    key = f"omni/{args.robot}/sense/image"
    publisher = session.declare_publisher(key, encoding=zenoh.Encoding(ENCODING),
                                          congestion_control=zenoh.CongestionControl.DROP)

    Gst.init(None)
    pipeline = Gst.parse_launch(args.pipeline + " ! appsink name=sink max-buffers=1 drop=true sync=false")
    sink = pipeline.get_by_name("sink")
    pipeline.set_state(Gst.State.PLAYING)
    seq = 0
    try:
        while True:
            sample = sink.emit("pull-sample")
            if sample is None:
                break
            # The wall clock when the buffer came out, less nothing: qtiqmmfsrc's own timestamps
            # are on the pipeline's clock, not the wheel states' (the bridge's wall clock).
            capture_ns = time.time_ns()
            caps = sample.get_caps().get_structure(0)
            width, height = caps.get_value("width"), caps.get_value("height")
            buf = sample.get_buffer()
            ok, info = buf.map(Gst.MapFlags.READ)
            if not ok:
                continue
            try:
                # GStreamer pads rows to 4 bytes: keep width bytes of each.
                stride = len(info.data) // height
                rows = b"".join(info.data[r * stride:r * stride + width] for r in range(height))
                publisher.put(pack(seq, time.time_ns(), capture_ns, width, height, rows))
            finally:
                buf.unmap(info)
            seq += 1
    finally:
        pipeline.set_state(Gst.State.NULL)
        session.close()


if __name__ == "__main__":
    main()
