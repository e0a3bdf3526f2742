//! Benchmark: encode + decode of one 125 Hz state package (the client's output recipe) and one
//! input package (the servo command), ns per package, with allocations counted by a counting
//! global allocator. Baseline in the same run: copying the same bytes (memcpy).
//!
//! Run: `cargo run --release -p bench --bin bench-rtde-codec`.

use shm_types::alloc_count::{CountingAllocator, allocations};
use std::hint::black_box;
use std::time::Instant;

use rtde::client::{ClientCodec, OUTPUT_TYPES};
use rtde::{RobotStateSample, ServoCommand, Value};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

const N: usize = 1_000_000;

fn time(mut f: impl FnMut(usize)) -> (f64, u64) {
    for i in 0..N / 10 {
        f(i);
    }
    let a0 = allocations();
    let t = Instant::now();
    for i in 0..N {
        f(i);
    }
    let ns = t.elapsed().as_nanos() as f64 / N as f64;
    (ns, allocations() - a0)
}

fn main() {
    let codec = ClientCodec::new(1, 1);
    let mut values: Vec<Value> = OUTPUT_TYPES
        .iter()
        .map(|t| Value::zero(*t).expect("usable type"))
        .collect();
    values[0] = Value::Double(1.0);
    values[1] = Value::Vector6d([0.0, -1.7, 1.7, -1.57, -1.57, 0.0]);
    values[5] = Value::Int32(7);
    let mut state = [0u8; 512];
    let mut input = [0u8; 512];
    let mut copy = [0u8; 512];
    let mut s = RobotStateSample::default();
    let mut decoded_inputs = [Value::Int32(0); 9];
    let state_len = codec
        .output_recipe()
        .encode_values(&values, &mut state)
        .expect("encode");

    // State package: the controller's encode, the client's decode.
    let (state_ns, state_allocs) = time(|i| {
        values[0] = Value::Double(i as f64 * 0.008);
        let n = codec
            .output_recipe()
            .encode_values(black_box(&values), &mut state)
            .expect("encode");
        codec
            .decode_data_package(black_box(&state[3..n]), &mut s)
            .expect("decode");
        black_box(&s);
    });
    // Input package: the client's encode, the controller's decode.
    let (input_ns, input_allocs) = time(|i| {
        let cmd = ServoCommand {
            target_tcp_pose: s.actual_tcp_pose,
            gripper: 0.5,
            active: true,
            watchdog: i as i32,
        };
        let n = codec
            .encode_command(black_box(&cmd), &mut input)
            .expect("encode");
        codec
            .input_recipe()
            .decode_values(black_box(&input[4..n]), &mut decoded_inputs)
            .expect("decode");
        black_box(&decoded_inputs);
    });
    let input_len = codec
        .encode_command(&ServoCommand::default(), &mut input)
        .expect("encode");
    // Baseline: copy each package's bytes there and back.
    let (base_state, _) = time(|_| {
        copy[..state_len].copy_from_slice(black_box(&state[..state_len]));
        state[..state_len].copy_from_slice(black_box(&copy[..state_len]));
    });
    let (base_input, _) = time(|_| {
        copy[..input_len].copy_from_slice(black_box(&input[..input_len]));
        input[..input_len].copy_from_slice(black_box(&copy[..input_len]));
    });
    println!("bench-rtde-codec: {N} iterations each");
    println!(
        "state package ({state_len} B): encode+decode {state_ns:.1} ns, allocations {state_allocs}, memcpy baseline {base_state:.1} ns, ratio {:.1}x",
        state_ns / base_state.max(1e-3)
    );
    println!(
        "input package ({input_len} B): encode+decode {input_ns:.1} ns, allocations {input_allocs}, memcpy baseline {base_input:.1} ns, ratio {:.1}x",
        input_ns / base_input.max(1e-3)
    );
    if state_allocs + input_allocs != 0 {
        eprintln!("FAIL: the cycle codec allocated");
        std::process::exit(1);
    }
}
