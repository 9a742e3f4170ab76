//! The CAN codec against hand-written bytes: every CiA 301 / 402 encoder and decoder, the
//! statusword table, malformed frames, and the candump `-L` line.
//!
//! Fixture: node 3 (the default design's flexor) unless a test says otherwise. The byte
//! vectors are written out from CiA 301 (NMT, SYNC, SDO, EMCY, heartbeat) and CiA 402
//! (the documented PDO mapping), not produced by the encoders under test.

use tendon_teleop::can::cia402::{self, *};
use tendon_teleop::can::{CanFrame, CandumpError, CandumpLine};

const NODE: u8 = 3;

fn bytes(f: &CanFrame) -> (u16, Vec<u8>) {
    (f.id, f.payload().to_vec())
}

#[test]
fn nmt_frames_have_the_cia301_bytes() {
    assert_eq!(bytes(&nmt(NmtCommand::Start, NODE)), (0x000, vec![0x01, 0x03]));
    assert_eq!(bytes(&nmt(NmtCommand::Stop, NODE)), (0x000, vec![0x02, 0x03]));
    assert_eq!(bytes(&nmt(NmtCommand::EnterPreOperational, 0)), (0x000, vec![0x80, 0x00]));
    assert_eq!(bytes(&nmt(NmtCommand::ResetNode, 127)), (0x000, vec![0x81, 0x7F]));
    assert_eq!(
        decode(&CanFrame::new(0x000, &[0x01, 0x03]).unwrap()),
        Ok(Message::Nmt { command: NmtCommand::Start, node: 3 })
    );
    assert_eq!(
        decode(&CanFrame::new(0x000, &[0x81, 0x00]).unwrap()),
        Ok(Message::Nmt { command: NmtCommand::ResetNode, node: 0 })
    );
}

#[test]
fn sync_is_0x080_with_no_data() {
    assert_eq!(bytes(&sync()), (0x080, vec![]));
    assert_eq!(decode(&sync()), Ok(Message::Sync { counter: None }));
    assert_eq!(decode(&CanFrame::new(0x080, &[7]).unwrap()), Ok(Message::Sync { counter: Some(7) }));
}

#[test]
fn rpdo1_is_controlword_then_target_little_endian() {
    // The documented frame 203#0F00E8030000 = controlword 0x000F, target 1000.
    assert_eq!(bytes(&rpdo1(NODE, 0x000F, 1000)), (0x203, vec![0x0F, 0x00, 0xE8, 0x03, 0x00, 0x00]));
    assert_eq!(bytes(&rpdo1(1, 0x0006, -2)), (0x201, vec![0x06, 0x00, 0xFE, 0xFF, 0xFF, 0xFF]));
    assert_eq!(
        decode(&CanFrame::new(0x203, &[0x0F, 0x00, 0xE8, 0x03, 0x00, 0x00]).unwrap()),
        Ok(Message::Rpdo1 { node: 3, controlword: 0x000F, target: 1000 })
    );
}

#[test]
fn tpdo1_is_statusword_then_position_little_endian() {
    assert_eq!(bytes(&tpdo1(NODE, 0x1237, 0x0102_0304)), (0x183, vec![0x37, 0x12, 0x04, 0x03, 0x02, 0x01]));
    assert_eq!(
        decode(&CanFrame::new(0x183, &[0x27, 0x00, 0x00, 0x00, 0x00, 0x80]).unwrap()),
        Ok(Message::Tpdo1 { node: 3, statusword: 0x0027, position: i32::MIN })
    );
}

#[test]
fn heartbeat_states_have_their_bytes() {
    for (state, b) in [
        (NmtState::BootUp, 0x00),
        (NmtState::Stopped, 0x04),
        (NmtState::Operational, 0x05),
        (NmtState::PreOperational, 0x7F),
    ] {
        assert_eq!(bytes(&heartbeat(NODE, state)), (0x703, vec![b]));
        assert_eq!(decode(&CanFrame::new(0x703, &[b]).unwrap()), Ok(Message::Heartbeat { node: 3, state }));
    }
    assert_eq!(decode(&CanFrame::new(0x703, &[0x06]).unwrap()), Err(DecodeError::BadHeartbeatState(0x06)));
}

#[test]
fn emcy_is_code_register_and_five_manufacturer_bytes() {
    let e = Emcy { code: 0x8611, register: 0x01, manufacturer: [1, 2, 3, 4, 5] };
    assert_eq!(bytes(&emcy(NODE, &e)), (0x083, vec![0x11, 0x86, 0x01, 1, 2, 3, 4, 5]));
    assert_eq!(
        decode(&CanFrame::new(0x083, &[0x11, 0x86, 0x01, 1, 2, 3, 4, 5]).unwrap()),
        Ok(Message::Emcy { node: 3, emcy: e })
    );
    assert!(!e.is_reset());
    assert!(Emcy { code: 0, register: 0, manufacturer: [0; 5] }.is_reset());
}

#[test]
fn sdo_download_of_mode_csp_and_its_answers() {
    // The brief's example: write 0x6060:00 = 8 (i8).
    let w = sdo_download(NODE, 0x6060, 0x00, SdoValue::I8(8));
    assert_eq!(bytes(&w), (0x603, vec![0x2F, 0x60, 0x60, 0x00, 0x08, 0, 0, 0]));
    assert_eq!(
        decode(&w),
        Ok(Message::SdoRequest {
            node: 3,
            request: SdoRequest::Download { index: 0x6060, sub: 0, data: [8, 0, 0, 0], size: 1 }
        })
    );
    let ack = sdo_download_ack(NODE, 0x6060, 0);
    assert_eq!(bytes(&ack), (0x583, vec![0x60, 0x60, 0x60, 0x00, 0, 0, 0, 0]));
    assert_eq!(
        decode(&ack),
        Ok(Message::SdoResponse { node: 3, response: SdoResponse::DownloadAck { index: 0x6060, sub: 0 } })
    );
    // Abort 0x06090030 (value range) on 0x580 + node, code little-endian.
    let ab = sdo_abort(NODE, 0x6060, 0, 0x0609_0030);
    assert_eq!(bytes(&ab), (0x583, vec![0x80, 0x60, 0x60, 0x00, 0x30, 0x00, 0x09, 0x06]));
    assert_eq!(
        decode(&ab),
        Ok(Message::SdoResponse { node: 3, response: SdoResponse::Abort { index: 0x6060, sub: 0, code: 0x0609_0030 } })
    );
    // Unsized expedited download (0x22) decodes as 4 bytes.
    assert_eq!(
        decode(&CanFrame::new(0x603, &[0x22, 0x7A, 0x60, 0x00, 1, 2, 3, 4]).unwrap()),
        Ok(Message::SdoRequest {
            node: 3,
            request: SdoRequest::Download { index: 0x607A, sub: 0, data: [1, 2, 3, 4], size: 4 }
        })
    );
}

#[test]
fn sdo_upload_request_and_expedited_responses() {
    let r = sdo_upload_request(NODE, 0x6064, 0);
    assert_eq!(bytes(&r), (0x603, vec![0x40, 0x64, 0x60, 0x00, 0, 0, 0, 0]));
    assert_eq!(decode(&r), Ok(Message::SdoRequest { node: 3, request: SdoRequest::Upload { index: 0x6064, sub: 0 } }));
    // i32 -> 0x43, u16 -> 0x4B, i8 -> 0x4F.
    let p = sdo_upload_response(NODE, 0x6064, 0, SdoValue::I32(-1000));
    assert_eq!(bytes(&p), (0x583, vec![0x43, 0x64, 0x60, 0x00, 0x18, 0xFC, 0xFF, 0xFF]));
    let s = sdo_upload_response(NODE, 0x6041, 0, SdoValue::U16(0x0627));
    assert_eq!(bytes(&s), (0x583, vec![0x4B, 0x41, 0x60, 0x00, 0x27, 0x06, 0, 0]));
    let m = sdo_upload_response(NODE, 0x6061, 0, SdoValue::I8(8));
    assert_eq!(bytes(&m), (0x583, vec![0x4F, 0x61, 0x60, 0x00, 0x08, 0, 0, 0]));
    assert_eq!(
        decode(&s),
        Ok(Message::SdoResponse {
            node: 3,
            response: SdoResponse::Upload { index: 0x6041, sub: 0, data: [0x27, 0x06, 0, 0], size: 2 }
        })
    );
}

#[test]
fn malformed_frames_are_rejected_with_a_reason() {
    let f = |id, d: &[u8]| CanFrame::new(id, d).unwrap();
    assert_eq!(decode(&f(0x000, &[0x01])), Err(DecodeError::WrongLength { id: 0, len: 1, expected: 2 }));
    assert_eq!(decode(&f(0x000, &[0x03, 0x01])), Err(DecodeError::BadNmtCommand(0x03)));
    assert_eq!(decode(&f(0x080, &[1, 2])), Err(DecodeError::WrongLength { id: 0x080, len: 2, expected: 0 }));
    assert_eq!(decode(&f(0x203, &[0x0F, 0])), Err(DecodeError::WrongLength { id: 0x203, len: 2, expected: 6 }));
    assert_eq!(decode(&f(0x183, &[0; 8])), Err(DecodeError::WrongLength { id: 0x183, len: 8, expected: 6 }));
    assert_eq!(decode(&f(0x083, &[0; 7])), Err(DecodeError::WrongLength { id: 0x083, len: 7, expected: 8 }));
    assert_eq!(
        decode(&f(0x603, &[0x2F, 0x60, 0x60])),
        Err(DecodeError::WrongLength { id: 0x603, len: 3, expected: 8 })
    );
    assert_eq!(decode(&f(0x703, &[])), Err(DecodeError::WrongLength { id: 0x703, len: 0, expected: 1 }));
    // Segmented SDO initiate (0x21) is not supported.
    assert_eq!(decode(&f(0x603, &[0x21, 0, 0, 0, 0, 0, 0, 0])), Err(DecodeError::BadSdoCommand(0x21)));
    // Ids of no object here: TPDO2 (0x283), LSS (0x7E5), RPDO1 base without a node (0x200).
    assert_eq!(decode(&f(0x283, &[0; 6])), Err(DecodeError::UnknownId(0x283)));
    assert_eq!(decode(&f(0x7E5, &[0; 8])), Err(DecodeError::UnknownId(0x7E5)));
    assert_eq!(decode(&f(0x200, &[0; 6])), Err(DecodeError::UnknownId(0x200)));
    assert_eq!(decode(&CanFrame::remote(0x703, 1).unwrap()), Err(DecodeError::UnknownId(0x703)));
}

#[test]
fn every_encoder_round_trips_through_decode() {
    let e = Emcy { code: 0x2310, register: 0x03, manufacturer: [9, 8, 7, 6, 5] };
    for node in [1u8, 64, 127] {
        let cases = [
            (nmt(NmtCommand::Stop, node), Message::Nmt { command: NmtCommand::Stop, node }),
            (heartbeat(node, NmtState::Operational), Message::Heartbeat { node, state: NmtState::Operational }),
            (emcy(node, &e), Message::Emcy { node, emcy: e }),
            (rpdo1(node, 0x1F, i32::MAX), Message::Rpdo1 { node, controlword: 0x1F, target: i32::MAX }),
            (tpdo1(node, 0x0008, -7), Message::Tpdo1 { node, statusword: 0x0008, position: -7 }),
        ];
        for (frame, msg) in cases {
            assert_eq!(decode(&frame), Ok(msg), "{frame:?}");
        }
    }
}

#[test]
fn statusword_table_with_the_standard_masks() {
    // CiA 402 statusword coding; real drives also set bits 4 (voltage), 7 (warning), 9 (remote).
    let table = [
        (0x0000, DriveState::NotReadyToSwitchOn),
        (0x0250, DriveState::SwitchOnDisabled),
        (0x0231, DriveState::ReadyToSwitchOn),
        (0x0233, DriveState::SwitchedOn),
        (0x0237, DriveState::OperationEnabled),
        (0x1637, DriveState::OperationEnabled),
        (0x0217, DriveState::QuickStopActive),
        (0x021F, DriveState::FaultReactionActive),
        (0x0218, DriveState::Fault),
        (0x2238, DriveState::Fault),
    ];
    for (sw, state) in table {
        assert_eq!(DriveState::from_statusword(sw), Some(state), "statusword {sw:#06x}");
    }
    // x01x 0101 is no state.
    assert_eq!(DriveState::from_statusword(0x0025), None);
    assert!(statusword_fault(0x0218));
    assert!(!statusword_fault(0x0237));
    assert!(statusword_following_error(0x2238));
    assert!(!statusword_following_error(0x0238));
    assert_eq!(cia402::CW_SHUTDOWN, 0x06);
    assert_eq!(cia402::CW_SWITCH_ON, 0x07);
    assert_eq!(cia402::CW_ENABLE_OPERATION, 0x0F);
    assert_eq!(cia402::CW_QUICK_STOP, 0x02);
    assert_eq!(cia402::CW_DISABLE_VOLTAGE, 0x00);
    assert_eq!(cia402::CW_FAULT_RESET, 0x80);
}

#[test]
fn candump_line_has_the_can_utils_format() {
    let f = rpdo1(3, 0x000F, 1000);
    let line = CandumpLine { ts_us: 1_700_000_000_123_456, iface: "vcan0", frame: f };
    assert_eq!(line.to_string(), "(1700000000.123456) vcan0 203#0F00E8030000");
    let sync_line = CandumpLine { ts_us: 1_700_000_000_000_007, iface: "can0", frame: sync() };
    assert_eq!(sync_line.to_string(), "(1700000000.000007) can0 080#");
    // Small time stamps are zero-padded to 10 digits, as candump's %010lu.
    let early = CandumpLine { ts_us: 1_500_000, iface: "vcan0", frame: heartbeat(1, NmtState::BootUp) };
    assert_eq!(early.to_string(), "(0000000001.500000) vcan0 701#00");
}

#[test]
fn candump_line_parses_and_round_trips() {
    let l = CandumpLine::parse("(1700000000.123456) vcan0 203#0F00E8030000\n").unwrap();
    assert_eq!(l.ts_us, 1_700_000_000_123_456);
    assert_eq!(l.iface, "vcan0");
    assert_eq!(l.frame, rpdo1(3, 0x000F, 1000));
    assert_eq!(CandumpLine::parse("(1700000000.000000) vcan0 080#").unwrap().frame, sync());
    // Lower-case hex is accepted on input.
    assert_eq!(CandumpLine::parse("(1.000001) c 583#600060000000000a").unwrap().frame.data[7], 0x0A);
    let r = CandumpLine::parse("(1700000000.000001) vcan0 123#R6").unwrap();
    assert_eq!(r.frame, CanFrame::remote(0x123, 6).unwrap());
    for f in [
        sync(),
        nmt(NmtCommand::Start, 0),
        sdo_download(127, 0x6060, 0, SdoValue::I8(8)),
        tpdo1(2, 0x0237, -123_456),
        CanFrame::remote(0x7FF, 0).unwrap(),
    ] {
        let text = CandumpLine { ts_us: 42_000_001, iface: "vcan0", frame: f }.to_string();
        let back = CandumpLine::parse(&text).unwrap();
        assert_eq!((back.ts_us, back.iface, back.frame), (42_000_001, "vcan0", f), "{text}");
    }
}

#[test]
fn candump_parse_rejects_bad_lines() {
    use CandumpError::*;
    let cases = [
        ("", Fields),
        ("(1.000000) vcan0", Fields),
        ("(1.000000) vcan0 080# extra", Fields),
        ("1.000000 vcan0 080#", Timestamp),
        ("(1.0001) vcan0 080#", Timestamp),
        ("(x.000000) vcan0 080#", Timestamp),
        ("(1.000000) vcan0 80#", Id),
        ("(1.000000) vcan0 800#", Id),
        ("(1.000000) vcan0 12345678#00", Id),
        ("(1.000000) vcan0 0800", Id),
        ("(1.000000) vcan0 080#0", Data),
        ("(1.000000) vcan0 080#0G", Data),
        ("(1.000000) vcan0 080#000102030405060708", Data),
        ("(1.000000) vcan0 080#R9", Data),
    ];
    for (line, err) in cases {
        assert_eq!(CandumpLine::parse(line), Err(err), "{line:?}");
    }
}
