//! Stage 1's anchor weight: balanced against the corrections by default, as given otherwise,
//! and off with `--no-anchors`.

use std::path::Path;
use trainer::flowcorrect::command::{CorrectArgs, balanced_anchor_weight};

fn args(extra: &[&str]) -> CorrectArgs {
    use clap::Parser;
    #[derive(Parser)]
    struct Wrap {
        #[command(flatten)]
        args: CorrectArgs,
    }
    let mut argv = vec!["correct", "--data", "d", "--base", "b", "--out", "o"];
    argv.extend_from_slice(extra);
    Wrap::parse_from(argv).args
}

#[test]
fn anchors_weigh_as_much_as_corrections_in_total_by_default() {
    assert_eq!(balanced_anchor_weight(30, 120), 0.25);
    // Fewer anchors than corrections: an anchor never outweighs a correction.
    assert_eq!(balanced_anchor_weight(30, 10), 1.0);
    assert_eq!(balanced_anchor_weight(30, 0), 1.0);
    let cfg = args(&[]).config(10, 30, 120);
    assert_eq!(cfg.flow_edit.anchor_weight, 0.25);
    let total_anchor = 120.0 * cfg.flow_edit.anchor_weight;
    assert_eq!(total_anchor, 30.0);
}

#[test]
fn a_given_anchor_weight_is_kept_and_no_anchors_turns_them_off() {
    let a = args(&["--anchor-weight", "0.5"]);
    assert_eq!(a.config(10, 30, 120).flow_edit.anchor_weight, 0.5);
    let d = CorrectArgs::new(Path::new("d"), Path::new("b"), Path::new("o"));
    assert_eq!(d.anchor_weight, None);
    let off = args(&["--no-anchors"]).config(10, 30, 120);
    assert!(!off.use_anchors);
}
