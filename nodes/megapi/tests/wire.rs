//! The MegaPi wire protocol byte for byte: the frames of `MEGAPI.md` and the seed, the reply
//! parser's resynchronisation, and the firmware's own frame parser.

use omni_megapi::wire::*;

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace().map(|h| u8::from_str_radix(h, 16).unwrap()).collect()
}

#[test]
fn motor_frames_byte_for_byte() {
    let table: [(u8, i16, &str); 10] = [
        // MEGAPI.md: the seed robot straight ahead.
        (3, -46, "ff 55 06 00 02 0a 03 d2 ff"),
        (2, 46, "ff 55 06 00 02 0a 02 2e 00"),
        (2, 50, "ff 55 06 00 02 0a 02 32 00"),
        (11, -50, "ff 55 06 00 02 0a 0b ce ff"),
        (3, 0, "ff 55 06 00 02 0a 03 00 00"),
        (10, 255, "ff 55 06 00 02 0a 0a ff 00"),
        (10, -255, "ff 55 06 00 02 0a 0a 01 ff"),
        (1, 256, "ff 55 06 00 02 0a 01 00 01"),
        (12, -1, "ff 55 06 00 02 0a 0c ff ff"),
        (9, i16::MIN, "ff 55 06 00 02 0a 09 00 80"),
    ];
    for (port, duty, bytes) in table {
        assert_eq!(motor_frame(port, duty).to_vec(), hex(bytes), "port {port} duty {duty}");
    }
}

#[test]
fn four_frames_in_one_buffer() {
    let update = motor_update(&[(11, -50), (2, 50), (3, -7), (10, 200)]);
    let expected = hex("ff 55 06 00 02 0a 0b ce ff  ff 55 06 00 02 0a 02 32 00 \
         ff 55 06 00 02 0a 03 f9 ff  ff 55 06 00 02 0a 0a c8 00");
    assert_eq!(update.to_vec(), expected);
    assert_eq!(UPDATE_LEN, 36);
    assert!((link_time_s(UPDATE_LEN, DEFAULT_BAUD) - 0.003125).abs() < 1e-12);
}

#[test]
fn version_request_bytes() {
    assert_eq!(version_request(7).to_vec(), hex("ff 55 03 07 01 00"));
}

#[test]
fn replies_byte_for_byte_and_back() {
    let table: Vec<(u8, Value, &str)> = vec![
        (1, Value::Byte(0x2a), "ff 55 01 01 2a 0d 0a"),
        (2, Value::Float(1.5), "ff 55 02 02 00 00 c0 3f 0d 0a"),
        (3, Value::Short(-2), "ff 55 03 03 fe ff 0d 0a"),
        (4, Value::Text("0e.01.018".into()), "ff 55 04 04 09 30 65 2e 30 31 2e 30 31 38 0d 0a"),
        (5, Value::Double(-0.25), "ff 55 05 05 00 00 80 be 0d 0a"),
        (6, Value::Long(-100_000), "ff 55 06 06 60 79 fe ff 0d 0a"),
        // idx 0x0d: must not be taken for the ack.
        (0x0d, Value::Byte(0x0a), "ff 55 0d 01 0a 0d 0a"),
        (0, Value::Text(String::new()), "ff 55 00 04 00 0d 0a"),
    ];
    for (idx, value, bytes) in table {
        let frame = reply_frame(idx, &value);
        assert_eq!(frame, hex(bytes), "{value:?}");
        let mut p = ReplyParser::new();
        assert_eq!(p.feed(&frame), vec![BoardEvent::Reply { idx, value: value.clone() }]);
        assert_eq!(p.pending(), 0);
    }
}

#[test]
fn board_stream_with_garbage_in_every_gap() {
    let mut stream = Vec::new();
    stream.extend_from_slice(b"\x00\x13garbage");
    stream.extend(banner(FIRMWARE_VERSION));
    stream.extend_from_slice(&ACK);
    stream.extend_from_slice(&[0xff, 0xff, 0x12]); // the second ff might start a frame
    stream.extend_from_slice(&ACK);
    stream.extend_from_slice(b"Versi\x00"); // a broken banner
    stream.extend(reply_frame(9, &Value::Short(300)));
    stream.extend_from_slice(&hex("ff 55 01 09 00 0d 0a")); // unknown type 9
    stream.extend_from_slice(&hex("ff 55 01 01 00 0d 0b")); // bad end
    stream.extend_from_slice(&ACK);
    let expected = vec![
        BoardEvent::Garbage(9),
        BoardEvent::Banner(FirmwareVersion::new(FIRMWARE_VERSION)),
        BoardEvent::Ack,
        BoardEvent::Garbage(3),
        BoardEvent::Ack,
        BoardEvent::Garbage(6),
        BoardEvent::Reply { idx: 9, value: Value::Short(300) },
        BoardEvent::Garbage(14),
        BoardEvent::Ack,
    ];
    // All at once, and one byte at a time, give the same events (garbage coalesced the
    // same way only when fed at once; byte by byte it arrives in runs).
    assert_eq!(ReplyParser::new().feed(&stream), expected);
    let mut p = ReplyParser::new();
    let mut events: Vec<BoardEvent> = stream.iter().flat_map(|b| p.feed(&[*b])).collect();
    coalesce_garbage(&mut events);
    assert_eq!(events, expected);
}

fn coalesce_garbage(events: &mut Vec<BoardEvent>) {
    let mut out: Vec<BoardEvent> = Vec::new();
    for e in events.drain(..) {
        match (out.last_mut(), &e) {
            (Some(BoardEvent::Garbage(n)), BoardEvent::Garbage(m)) => *n += m,
            _ => out.push(e),
        }
    }
    *events = out;
}

#[test]
fn incomplete_frames_wait_for_more_bytes() {
    let mut p = ReplyParser::new();
    let frame = reply_frame(1, &Value::Text("abc".into()));
    for &b in &frame[..frame.len() - 1] {
        assert_eq!(p.feed(&[b]), vec![]);
    }
    assert_eq!(p.feed(&frame[frame.len() - 1..]).len(), 1);
    assert_eq!(p.feed(b"Version: 0e.01"), vec![]);
    assert_eq!(p.feed(b".018\r"), vec![]);
    assert_eq!(p.feed(b"\n"), vec![BoardEvent::Banner(FirmwareVersion::new("0e.01.018"))]);
}

#[test]
fn an_endless_banner_is_garbage() {
    let mut p = ReplyParser::new();
    let mut line = b"Version: ".to_vec();
    line.extend(std::iter::repeat_n(b'x', 200));
    let events = p.feed(&line);
    assert!(events.iter().all(|e| matches!(e, BoardEvent::Garbage(_))), "{events:?}");
    assert!(p.pending() < MAX_BANNER_LEN);
}

#[test]
fn firmware_versions() {
    let table = [
        ("0e.01.018", Some((0x0e, 1, 18))),
        (" 0e.01.016 ", Some((0x0e, 1, 16))),
        ("06.01.107", Some((6, 1, 107))),
        ("v1.2", None),
        ("0e.01.018.1", None),
        ("", None),
    ];
    for (text, parts) in table {
        assert_eq!(FirmwareVersion::new(text).parts(), parts, "{text:?}");
    }
}

#[test]
fn firmware_parser_cuts_motor_frames() {
    let mut fw = FirmwareParser::new();
    let update = motor_update(&[(11, -50), (2, 50), (3, 0), (10, 255)]);
    let commands: Vec<HostCommand> = fw.feed(&update).iter().map(HostFrame::command).collect();
    assert_eq!(
        commands,
        vec![
            HostCommand::Motor { port: 11, duty: -50 },
            HostCommand::Motor { port: 2, duty: 50 },
            HostCommand::Motor { port: 3, duty: 0 },
            HostCommand::Motor { port: 10, duty: 255 },
        ]
    );
    let version: Vec<HostCommand> =
        fw.feed(&version_request(3)).iter().map(HostFrame::command).collect();
    assert_eq!(version, vec![HostCommand::GetVersion { idx: 3 }]);
}

#[test]
fn firmware_parser_resynchronises_like_the_board() {
    let table: Vec<(Vec<u8>, Vec<HostCommand>)> = vec![
        // Garbage before a frame is skipped.
        (
            [b"\x00\x55\xffxx".as_slice(), &motor_frame(2, 9)].concat(),
            vec![HostCommand::Motor { port: 2, duty: 9 }],
        ),
        // A truncated frame swallows the start of the next one (as on the board), then the
        // frame after that is obeyed: why the bridge writes its last zeros twice.
        (
            [&motor_frame(2, 9)[..5], &motor_frame(3, 0), &motor_frame(10, 0)].concat(),
            vec![
                HostCommand::Other { action: 2, device: 0xff },
                HostCommand::Motor { port: 10, duty: 0 },
            ],
        ),
        // A zero length runs to the end of the firmware's buffer; the next frame is obeyed.
        (
            [&hex("ff 55 00")[..], &[0u8; 60], &motor_frame(11, -3)].concat(),
            vec![HostCommand::Motor { port: 11, duty: -3 }],
        ),
    ];
    for (bytes, expected) in table {
        let got: Vec<HostCommand> =
            FirmwareParser::new().feed(&bytes).iter().map(HostFrame::command).collect();
        assert_eq!(got, expected, "{bytes:02x?}");
    }
}
