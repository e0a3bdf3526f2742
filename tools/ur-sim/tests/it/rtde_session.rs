//! The controller side of an RTDE connection, sans-IO: what real clients send is accepted
//! (trailing commas, repeated `v`, input recipes numbered 1, 2, 3 …, `P` before `S`, the same
//! register in several recipes), a second connection gets `IN_USE`, and bad data is an error.

use rtde::messages::encode;
use rtde::{Framer, Reply, RtdeError};
use ur_sim::rtde_session::{InputOwners, RtdeSession};
use ur_sim::{SimConfig, UrSim};

struct Peer {
    session: RtdeSession,
}

impl Peer {
    fn send(
        &mut self,
        sim: &mut UrSim,
        owners: &mut InputOwners,
        pkg: &[u8],
    ) -> Result<Vec<u8>, RtdeError> {
        let mut f = Framer::new();
        f.push(pkg);
        let p = f.next_package()?.expect("whole package");
        let mut out = Vec::new();
        self.session.handle(p, sim, owners, &mut out)?;
        Ok(out)
    }
}

fn reply(bytes: &[u8]) -> String {
    let mut f = Framer::new();
    f.push(bytes);
    let p = f.next_package().unwrap().unwrap();
    format!("{:?}", Reply::decode(p.ty, p.payload).unwrap())
}

#[test]
fn tolerates_what_real_clients_send() {
    let mut sim = UrSim::new(SimConfig::default(), 0);
    let mut owners = InputOwners::new();
    let mut a = Peer {
        session: RtdeSession::new(1),
    };
    let mut b = [0u8; 1024];
    // P before any S.
    let n = encode::pause(&mut b).unwrap();
    assert_eq!(
        reply(&a.send(&mut sim, &mut owners, &b[..n]).unwrap()),
        "Pause(true)"
    );
    let n = encode::request_protocol_version(&mut b, 2).unwrap();
    assert_eq!(
        reply(&a.send(&mut sim, &mut owners, &b[..n]).unwrap()),
        "ProtocolVersion(true)"
    );
    // v twice.
    for _ in 0..2 {
        let n = encode::get_controller_version(&mut b).unwrap();
        assert!(
            reply(&a.send(&mut sim, &mut owners, &b[..n]).unwrap()).contains("major: 3, minor: 15")
        );
    }
    // S without an output recipe is refused.
    let n = encode::start(&mut b).unwrap();
    assert_eq!(
        reply(&a.send(&mut sim, &mut owners, &b[..n]).unwrap()),
        "Start(false)"
    );
    // Output names with a trailing comma.
    let n = encode::setup_outputs(
        &mut b,
        125.0,
        &["timestamp", "actual_q", "runtime_state", ""],
    )
    .unwrap();
    let r = reply(&a.send(&mut sim, &mut owners, &b[..n]).unwrap());
    assert!(
        r.contains("recipe_id: 1") && r.contains("DOUBLE,VECTOR6D,UINT32"),
        "{r}"
    );
    // Input recipes 1, 2, 3, the same register in several.
    for (k, names) in [
        &["input_int_register_0", "input_double_register_0"][..],
        &["input_int_register_0"][..],
        &["input_int_register_0", "input_double_register_1", "nope"][..],
        &["input_int_register_0", "input_double_register_1"][..],
    ]
    .iter()
    .enumerate()
    {
        let n = encode::setup_inputs(&mut b, names).unwrap();
        let r = reply(&a.send(&mut sim, &mut owners, &b[..n]).unwrap());
        let want = match k {
            0 => "recipe_id: 1",
            1 => "recipe_id: 2",
            2 => "recipe_id: 0",
            _ => "recipe_id: 3",
        };
        assert!(r.contains(want), "recipe {k}: {r}");
        if k == 2 {
            assert!(r.contains("NOT_FOUND"));
        }
    }
    let n = encode::start(&mut b).unwrap();
    assert_eq!(
        reply(&a.send(&mut sim, &mut owners, &b[..n]).unwrap()),
        "Start(true)"
    );
    // Data for recipe 3 lands in the registers.
    let mut pkg = vec![0, 0, b'U', 3];
    pkg.extend_from_slice(&77i32.to_be_bytes());
    pkg.extend_from_slice(&2.5f64.to_be_bytes());
    let len = pkg.len() as u16;
    pkg[..2].copy_from_slice(&len.to_be_bytes());
    assert!(a.send(&mut sim, &mut owners, &pkg).unwrap().is_empty());
    assert_eq!(sim.registers.input_int[0], 77);
    assert_eq!(sim.registers.input_double[1], 2.5);
    // An output package is due every cycle at 125 Hz and has the recipe's length.
    assert!(a.session.output_due(1));
    let n = a.session.encode_output(&sim, &mut b).unwrap();
    assert_eq!(n, 3 + 1 + 8 + 48 + 4);
    // Unknown recipe and wrong length: errors (the connection closes).
    pkg[3] = 9;
    assert!(matches!(
        a.send(&mut sim, &mut owners, &pkg),
        Err(RtdeError::UnknownRecipe(9))
    ));
    pkg[3] = 2;
    assert!(matches!(
        a.send(&mut sim, &mut owners, &pkg),
        Err(RtdeError::DataLength { .. })
    ));
    // Another connection asking for a register this one owns gets IN_USE; after release, not.
    let mut c = Peer {
        session: RtdeSession::new(2),
    };
    let n = encode::setup_inputs(&mut b, &["input_int_register_0"]).unwrap();
    let r = reply(&c.send(&mut sim, &mut owners, &b[..n]).unwrap());
    assert!(r.contains("IN_USE") && r.contains("recipe_id: 0"), "{r}");
    a.session.release(&mut owners);
    let r = reply(&c.send(&mut sim, &mut owners, &b[..n]).unwrap());
    assert!(r.contains("recipe_id: 1"), "{r}");
}

#[test]
fn output_frequency_divides_the_controller_rate() {
    let mut sim = UrSim::new(SimConfig::default(), 0);
    let mut owners = InputOwners::new();
    let mut a = Peer {
        session: RtdeSession::new(1),
    };
    let mut b = [0u8; 256];
    let n = encode::setup_outputs(&mut b, 25.0, &["timestamp"]).unwrap();
    a.send(&mut sim, &mut owners, &b[..n]).unwrap();
    let n = encode::start(&mut b).unwrap();
    a.send(&mut sim, &mut owners, &b[..n]).unwrap();
    let due: Vec<u64> = (1..=20).filter(|c| a.session.output_due(*c)).collect();
    assert_eq!(due, [5, 10, 15, 20]);
    // Above 125 Hz on a CB3: refused (recipe id 0).
    let mut d = Peer {
        session: RtdeSession::new(2),
    };
    let n = encode::setup_outputs(&mut b, 500.0, &["timestamp"]).unwrap();
    assert!(reply(&d.send(&mut sim, &mut owners, &b[..n]).unwrap()).contains("recipe_id: 0"));
}
