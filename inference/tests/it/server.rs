//! The serving core's schedule: which row of the policy's chunk is executed first.

use inference::server::first_executed_row;

#[test]
fn the_first_executed_row_is_the_one_due_at_the_start() {
    use shm_types::dims::{ACTION_PERIOD_NS as P, H_EXEC, H_PRED, K_OBS};
    let oldest = 10 * P;
    // Row k of the policy's chunk is the action at oldest + k · 0.1 s.
    assert_eq!(first_executed_row(oldest + P, oldest), 1);
    assert_eq!(first_executed_row(oldest + 2 * P + 40_000_000, oldest), 2);
    assert_eq!(first_executed_row(oldest + 2 * P + 60_000_000, oldest), 3);
    // Never before the newest observation's row, never so late that H_EXEC rows are missing.
    assert_eq!(first_executed_row(oldest, oldest), (K_OBS - 1) as u32);
    assert_eq!(first_executed_row(oldest - P, oldest), (K_OBS - 1) as u32);
    assert_eq!(
        first_executed_row(oldest + 9 * P, oldest),
        (H_PRED - H_EXEC) as u32
    );
}
