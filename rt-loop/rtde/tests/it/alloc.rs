//! Encoding and decoding one cycle's packages allocates nothing (counting global allocator).

use shm_types::alloc_count::{CountingAllocator, thread_allocations};

use rtde::client::{ClientCodec, OUTPUT_TYPES};
use rtde::{Framer, RobotStateSample, ServoCommand, Value};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn one_cycle_encode_and_decode_does_not_allocate() {
    let codec = ClientCodec::new(1, 1);
    let vals: Vec<Value> = OUTPUT_TYPES
        .iter()
        .map(|t| Value::zero(*t).unwrap())
        .collect();
    let mut state_pkg = [0u8; 512];
    let n_state = codec
        .output_recipe()
        .encode_values(&vals, &mut state_pkg)
        .unwrap();
    let mut framer = Framer::new();
    let mut out = [0u8; 512];
    let mut s = RobotStateSample::default();
    let mut inputs = [Value::Int32(0); 9];
    let before = thread_allocations();
    for k in 0..1000 {
        framer.push(&state_pkg[..n_state]);
        let p = framer.next_package().unwrap().unwrap();
        codec.decode_data_package(p.payload, &mut s).unwrap();
        let cmd = ServoCommand {
            target_tcp_pose: s.actual_tcp_pose,
            gripper: 0.5,
            active: true,
            watchdog: k,
        };
        let n = codec.encode_command(&cmd, &mut out).unwrap();
        codec
            .input_recipe()
            .decode_values(&out[4..n], &mut inputs)
            .unwrap();
        let n = codec
            .output_recipe()
            .encode_values(&vals, &mut state_pkg)
            .unwrap();
        assert_eq!(n, n_state);
    }
    let after = thread_allocations();
    assert_eq!(after - before, 0, "allocations in the cycle codec");
    assert_eq!(inputs[1], Value::Int32(999));
}
