//! The RTDE codec: round trips of every package type, the tolerance real clients need, and
//! malformed input (errors, never panics), with a bounded property test over the decoder.

use proptest::prelude::*;
use rtde::client::{ClientCodec, OUTPUT_TYPES, output_names};
use rtde::messages::{ControllerVersion, NameList, encode};
use rtde::{
    FieldType, Framer, PackageType, Recipe, RegisterRange, Reply, Request, RobotStateSample,
    RtdeError, ServoCommand, Value,
};

fn one(bytes: &[u8]) -> (PackageType, Vec<u8>) {
    let mut f = Framer::new();
    assert_eq!(f.push(bytes), bytes.len());
    let p = f.next_package().unwrap().expect("a whole package");
    let out = (p.ty, p.payload.to_vec());
    assert!(f.next_package().unwrap().is_none());
    f.finish().unwrap();
    out
}

#[test]
fn every_request_round_trips() {
    let mut b = [0u8; 512];
    let n = encode::request_protocol_version(&mut b, 2).unwrap();
    assert_eq!(&b[..n], &[0, 5, b'V', 0, 2]);
    let (t, p) = one(&b[..n]);
    assert_eq!(Request::decode(t, &p).unwrap(), Request::ProtocolVersion(2));

    let n = encode::get_controller_version(&mut b).unwrap();
    let (t, p) = one(&b[..n]);
    assert_eq!(Request::decode(t, &p).unwrap(), Request::ControllerVersion);

    let n = encode::setup_outputs(&mut b, 125.0, &["timestamp", "actual_q"]).unwrap();
    let (t, p) = one(&b[..n]);
    match Request::decode(t, &p).unwrap() {
        Request::SetupOutputs { frequency, names } => {
            assert_eq!(frequency, 125.0);
            assert_eq!(names.iter().collect::<Vec<_>>(), ["timestamp", "actual_q"]);
        }
        other => panic!("{other:?}"),
    }
    let n = encode::setup_inputs(&mut b, &["input_int_register_24"]).unwrap();
    let (t, p) = one(&b[..n]);
    assert!(matches!(Request::decode(t, &p).unwrap(), Request::SetupInputs(n) if n.len() == 1));
    let n = encode::start(&mut b).unwrap();
    assert_eq!(
        Request::decode(one(&b[..n]).0, &[]).unwrap(),
        Request::Start
    );
    let n = encode::pause(&mut b).unwrap();
    assert_eq!(
        Request::decode(one(&b[..n]).0, &[]).unwrap(),
        Request::Pause
    );
    let n = encode::text(&mut b, "hello", "client", 3).unwrap();
    let (t, p) = one(&b[..n]);
    assert_eq!(
        Request::decode(t, &p).unwrap(),
        Request::Text {
            message: "hello",
            source: "client",
            level: 3
        }
    );
}

#[test]
fn every_reply_round_trips() {
    let mut b = [0u8; 512];
    let v = ControllerVersion {
        major: 3,
        minor: 15,
        bugfix: 7,
        build: 106331,
    };
    let n = encode::controller_version(&mut b, &v).unwrap();
    assert_eq!(n, 3 + 16);
    let (t, p) = one(&b[..n]);
    assert_eq!(Reply::decode(t, &p).unwrap(), Reply::ControllerVersion(v));
    for ty in [
        PackageType::RequestProtocolVersion,
        PackageType::Start,
        PackageType::Pause,
    ] {
        let n = encode::accepted(&mut b, ty, true).unwrap();
        let (t, p) = one(&b[..n]);
        let r = Reply::decode(t, &p).unwrap();
        assert!(
            matches!(
                r,
                Reply::ProtocolVersion(true) | Reply::Start(true) | Reply::Pause(true)
            ),
            "{r:?}"
        );
    }
    let all: Vec<FieldType> = FieldType::ALL.to_vec();
    let n = encode::setup_reply(&mut b, PackageType::SetupOutputs, 1, &all).unwrap();
    let (t, p) = one(&b[..n]);
    match Reply::decode(t, &p).unwrap() {
        Reply::SetupOutputs {
            recipe_id: 1,
            types,
        } => {
            assert_eq!(types.iter().collect::<Result<Vec<_>, _>>().unwrap(), all);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn trailing_commas_and_blanks_in_name_lists_are_dropped() {
    let l = NameList("timestamp,actual_q, ,output_int_register_0,");
    assert_eq!(
        l.iter().collect::<Vec<_>>(),
        ["timestamp", "actual_q", "output_int_register_0"]
    );
}

#[test]
fn values_of_every_type_round_trip_through_a_recipe() {
    let values = [
        Value::Bool(true),
        Value::Uint8(7),
        Value::Uint32(0xdead_beef),
        Value::Int32(-5),
        Value::Uint64(u64::MAX - 1),
        Value::Double(-1.25),
        Value::Vector3d([1.0, 2.0, 3.0]),
        Value::Vector6d([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]),
        Value::Vector6Int32([-1, 2, -3, 4, -5, 6]),
        Value::Vector6Uint32([1, 2, 3, 4, 5, 6]),
    ];
    let types: Vec<FieldType> = values.iter().map(Value::field_type).collect();
    let r = Recipe::new(3, &types).unwrap();
    assert_eq!(r.payload_len(), 1 + 1 + 4 + 4 + 8 + 8 + 24 + 48 + 24 + 24);
    let mut b = [0u8; 512];
    let n = r.encode_values(&values, &mut b).unwrap();
    let (t, p) = one(&b[..n]);
    assert_eq!(t, PackageType::DataPackage);
    assert_eq!(p[0], 3);
    let mut out = [Value::Bool(false); 10];
    r.decode_values(&p[1..], &mut out).unwrap();
    assert_eq!(out, values);
    // A value of the wrong type is refused.
    let mut bad = values;
    bad[0] = Value::Int32(1);
    assert!(matches!(
        r.encode_values(&bad, &mut b),
        Err(RtdeError::TypeMismatch { .. })
    ));
}

#[test]
fn recipe_with_not_found_or_in_use_is_unusable() {
    for bad in [FieldType::NotFound, FieldType::InUse] {
        let e = Recipe::new(1, &[FieldType::Double, bad]).unwrap_err();
        assert!(
            matches!(e, RtdeError::FieldUnavailable { index: 1, ty } if ty == bad),
            "{e:?}"
        );
    }
}

#[test]
fn client_codec_state_and_command_round_trip_and_refuse_bad_packages() {
    assert_eq!(output_names(RegisterRange::Upper).len(), OUTPUT_TYPES.len());
    let codec = ClientCodec::new(1, 1);
    let mut vals: Vec<Value> = OUTPUT_TYPES
        .iter()
        .map(|t| Value::zero(*t).unwrap())
        .collect();
    vals[0] = Value::Double(12.5);
    vals[1] = Value::Vector6d([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    vals[5] = Value::Int32(7);
    vals[11] = Value::Int32(2);
    let mut b = [0u8; 512];
    let n = codec.output_recipe().encode_values(&vals, &mut b).unwrap();
    let mut s = RobotStateSample::default();
    codec.decode_data_package(&b[3..n], &mut s).unwrap();
    assert_eq!(s.timestamp, 12.5);
    assert_eq!(s.actual_q[5], 6.0);
    assert_eq!(s.robot_mode, 7);
    assert_eq!(s.script_state, rtde::ScriptState::Servoing);
    // Unknown recipe, short and long payloads.
    let mut other = b;
    other[3] = 9;
    assert!(matches!(
        codec.decode_data_package(&other[3..n], &mut s),
        Err(RtdeError::UnknownRecipe(9))
    ));
    assert!(matches!(
        codec.decode_data_package(&b[3..n - 1], &mut s),
        Err(RtdeError::DataLength { .. })
    ));
    let mut long = b[3..n].to_vec();
    long.push(0);
    assert!(codec.decode_data_package(&long, &mut s).is_err());
    // Commands: the input recipe's shape, and NaN targets refused.
    let cmd = ServoCommand {
        target_tcp_pose: [0.5, 0.1, 0.4, 0.0, 3.0, 0.0],
        gripper: 0.3,
        active: true,
        watchdog: 41,
    };
    let n = codec.encode_command(&cmd, &mut b).unwrap();
    let mut vals = [Value::Int32(0); 9];
    codec
        .input_recipe()
        .decode_values(&b[4..n], &mut vals)
        .unwrap();
    assert_eq!(vals[0], Value::Int32(1));
    assert_eq!(vals[1], Value::Int32(41));
    assert_eq!(vals[2], Value::Double(0.5));
    assert_eq!(vals[8], Value::Double(0.3));
    let nan = ServoCommand {
        target_tcp_pose: [f64::NAN; 6],
        ..cmd
    };
    assert!(matches!(
        codec.encode_command(&nan, &mut b),
        Err(RtdeError::InvalidCommand(_))
    ));
}

#[test]
fn malformed_streams_give_errors() {
    // Size field below the header length.
    let mut f = Framer::new();
    f.push(&[0, 2, b'V']);
    assert!(matches!(f.next_package(), Err(RtdeError::BadSize(2))));
    // Size field above the largest package.
    let mut f = Framer::new();
    f.push(&[0xff, 0xff, b'U']);
    assert!(matches!(f.next_package(), Err(RtdeError::BadSize(_))));
    // Unknown type.
    let mut f = Framer::new();
    f.push(&[0, 3, b'X']);
    assert!(matches!(
        f.next_package(),
        Err(RtdeError::UnknownPackageType(b'X'))
    ));
    // Truncated header at end of stream.
    let mut f = Framer::new();
    f.push(&[0, 5]);
    assert!(f.next_package().unwrap().is_none());
    assert!(matches!(f.finish(), Err(RtdeError::Truncated)));
    // Size field says more than the type carries: `V` with 4 payload bytes.
    assert!(matches!(
        Request::decode(PackageType::RequestProtocolVersion, &[0, 2, 0, 0]),
        Err(RtdeError::TrailingBytes(2))
    ));
    // ... or less: a controller version of 15 bytes.
    assert!(matches!(
        Reply::decode(PackageType::GetControllerVersion, &[0; 15]),
        Err(RtdeError::Truncated)
    ));
    // A reply with an unknown type string.
    assert!(
        Reply::decode(PackageType::SetupOutputs, b"\x01DOUBLE,FLOAT128")
            .and_then(|r| match r {
                Reply::SetupOutputs { recipe_id, types } =>
                    Recipe::from_reply(recipe_id, types).map(|_| ()),
                _ => Ok(()),
            })
            .is_err()
    );
}

fn stream_of_packages() -> Vec<u8> {
    let mut s = Vec::new();
    let mut b = [0u8; 512];
    let n = encode::request_protocol_version(&mut b, 2).unwrap();
    s.extend_from_slice(&b[..n]);
    let n = encode::setup_outputs(&mut b, 125.0, &["timestamp", "actual_q", "actual_TCP_pose"])
        .unwrap();
    s.extend_from_slice(&b[..n]);
    let n = encode::text(&mut b, "hi", "x", 2).unwrap();
    s.extend_from_slice(&b[..n]);
    let codec = ClientCodec::new(1, 2);
    let n = codec
        .encode_command(&ServoCommand::default(), &mut b)
        .unwrap();
    s.extend_from_slice(&b[..n]);
    s
}

fn packages(chunks: &[&[u8]]) -> Result<Vec<(PackageType, Vec<u8>)>, RtdeError> {
    let mut f = Framer::new();
    let mut out = Vec::new();
    for c in chunks {
        let mut rest = *c;
        while !rest.is_empty() {
            let k = f.push(rest);
            rest = &rest[k..];
            while let Some(p) = f.next_package()? {
                out.push((p.ty, p.payload.to_vec()));
            }
        }
    }
    f.finish()?;
    Ok(out)
}

proptest! {
    // A fixed seed: every run checks the same cases, and a failure reproduces.
    #![proptest_config(ProptestConfig {
        cases: 512,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5254_4445),
        ..ProptestConfig::default()
    })]

    /// Cut anywhere, fed in any chunks: the same packages; cut short: an error.
    #[test]
    fn a_stream_cut_anywhere_frames_the_same_or_errors(cut1 in 0usize..200, cut2 in 0usize..200) {
        let s = stream_of_packages();
        let whole = packages(&[&s]).unwrap();
        let (a, b) = (cut1.min(s.len()), cut2.min(s.len()));
        let (a, b) = (a.min(b), a.max(b));
        prop_assert_eq!(packages(&[&s[..a], &s[a..b], &s[b..]]).unwrap(), whole.clone());
        // Truncated at b: either the cut fell between packages, or it is an error.
        match packages(&[&s[..b]]) {
            Ok(p) => prop_assert!(whole.starts_with(&p)),
            Err(e) => prop_assert!(matches!(e, RtdeError::Truncated)),
        }
    }

    /// Arbitrary bytes never panic the framer or either decoder.
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut f = Framer::new();
        f.push(&bytes);
        let codec = ClientCodec::new(1, 1);
        let mut s = RobotStateSample::default();
        while let Ok(Some(p)) = f.next_package() {
            let _ = Request::decode(p.ty, p.payload);
            if let Ok(Reply::SetupOutputs { recipe_id, types } | Reply::SetupInputs { recipe_id, types }) = Reply::decode(p.ty, p.payload) {
                let _ = Recipe::from_reply(recipe_id, types);
            }
            let _ = codec.decode_data_package(p.payload, &mut s);
        }
    }

    /// Arbitrary payloads behind a valid header never panic either decoder.
    #[test]
    fn arbitrary_payloads_never_panic(ty in prop::sample::select(b"VvMUOISP".to_vec()), payload in proptest::collection::vec(any::<u8>(), 0..300)) {
        let t = PackageType::from_byte(ty).unwrap();
        let _ = Request::decode(t, &payload);
        let _ = Reply::decode(t, &payload);
    }
}
