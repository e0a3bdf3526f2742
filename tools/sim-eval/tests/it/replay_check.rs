//! The replay invariant inside the trainer's loader, on recordings of the simulated clock:
//! every chunk of a recording of the bundled policy is reproduced by the trainer's own base
//! ODE from its logged x0 (the first chunk too, whose observation is stamped 0 because the
//! simulated clock starts there), and a recording with one chunk it does not reproduce is
//! refused whole, named with that chunk, while the others train.

use shm_types::episode::{ChunkRecord, Episode, EpisodeWriter, Outcome};
use sim_eval::evaluation::PolicyChunkSource;
use sim_eval::evaluation::correction::collect;
use std::path::Path;
use tabletop::task::{TaskGeometry, TaskKind};
use tabletop::teacher::TeacherConfig;
use trainer::dataset::corrections::{CorrectionSample, Selection, load_corrections};
use trainer::flowcorrect::base::BasePolicy;
use trainer::flowcorrect::command::edit_samples;
use trainer::flowcorrect::config::FlowCorrectConfig;
use trainer::flowcorrect::encoder::OrtConditioner;
use trainer::flowcorrect::rebase::{REPLAY_TOLERANCE, ReplayCheck, rebase_on_end_points};

fn policy() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/pick-place/base")
}

/// The trainer's replay check over every sample of `dir`: what it found and how many samples
/// of each episode it kept.
fn replay(dir: &Path) -> (ReplayCheck, Vec<CorrectionSample>) {
    let set = load_corrections(dir, &Selection::default()).unwrap();
    let joined: Vec<CorrectionSample> = set
        .corrections
        .iter()
        .chain(&set.uncorrected)
        .cloned()
        .collect();
    let base = BasePolicy::load(&policy()).unwrap();
    let samples = {
        let mut conditioner = OrtConditioner::new(&base.package, 1).unwrap();
        edit_samples(&joined, &base, &mut conditioner).unwrap()
    };
    let rows = FlowCorrectConfig::new(dir, dir, dir).trunk_rows(&base.package.manifest.dims);
    let mut trunk = base.trunk(1, rows).unwrap();
    let refs: Vec<&CorrectionSample> = joined.iter().collect();
    let (kept, check) =
        rebase_on_end_points(&mut trunk, &base, &refs, samples, REPLAY_TOLERANCE).unwrap();
    // Kept samples keep their order: the joined chunks of the episodes not refused.
    let kept_joined: Vec<CorrectionSample> = joined
        .into_iter()
        .filter(|j| !check.refused.iter().any(|r| r.episode == j.episode))
        .collect();
    assert_eq!(kept.len(), kept_joined.len());
    (check, kept_joined)
}

/// Rewrites `path` with chunk `seq` changed by `edit`.
fn rewrite_chunk(path: &Path, seq: u64, edit: impl Fn(&mut ChunkRecord)) {
    let ep = Episode::read(path).unwrap();
    let mut w = EpisodeWriter::create(path, &ep.meta).unwrap();
    for o in &ep.observations {
        w.observation(o).unwrap();
    }
    for c in &ep.chunks {
        let mut c = c.clone();
        if c.seq == seq {
            edit(&mut c);
        }
        w.chunk(&c).unwrap();
    }
    for s in &ep.steps {
        w.step(s).unwrap();
    }
    w.finish(ep.meta.outcome.unwrap_or(Outcome::Failure))
        .unwrap();
}

/// Rewrites `path` with the x0 of chunk `seq` moved by 0.5 (normalised) in every entry.
fn tamper(path: &Path, seq: u64) {
    rewrite_chunk(path, seq, |c| {
        c.x0.iter_mut().flatten().for_each(|v| *v += 0.5)
    });
}

/// Rewrites `path` with the seam guide of chunk `seq` moved by 0.5 (normalised) in every entry.
fn tamper_guide(path: &Path, seq: u64) {
    rewrite_chunk(path, seq, |c| {
        c.guide.iter_mut().flatten().for_each(|v| *v += 0.5)
    });
}

#[test]
fn the_trainer_reproduces_every_recorded_chunk_and_refuses_an_episode_it_does_not() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("episodes");
    let g = TaskGeometry::paper(TaskKind::PickPlace);
    let mut src = PolicyChunkSource::load(&policy(), None, 1).unwrap();
    let got = collect(g, 3, 2, 0, 11, TeacherConfig::default(), &mut src, &dir).unwrap();
    assert_eq!(got.corrected.len(), 2);

    let (check, kept) = replay(&dir);
    println!("{check:?}");
    assert!(check.refused.is_empty(), "{:?}", check.refused);
    assert!(check.checked >= 16, "{check:?}");
    assert!(check.worst <= 1e-5, "{check:?}");
    assert!(
        kept.iter().any(|j| j.chunk_seq == 1),
        "the first chunk is kept"
    );

    let bad = got.corrected[1].1.clone();
    tamper(&bad, 3);
    let (check, kept) = replay(&dir);
    println!("{:?}", check.refused);
    assert_eq!(check.refused.len(), 1, "{:?}", check.refused);
    let why = &check.refused[0];
    assert_eq!((&why.episode, why.chunk_seq), (&bad, 3), "{why}");
    assert!(why.deviation.is_none_or(|d| d > 1e-2), "{why}");
    println!("{why}");
    assert!(!kept.is_empty() && kept.iter().all(|j| j.episode != bad));
}

#[test]
fn with_seam_guidance_every_chunk_records_its_guide_and_the_trainer_reproduces_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("episodes");
    let g = TaskGeometry::paper(TaskKind::PickPlace);
    let seam = inference::seam::SeamConfig {
        enabled: true,
        decay_rows: 2,
    };
    let mut src = PolicyChunkSource::load(&policy(), None, 1)
        .unwrap()
        .with_seam(seam);
    let got = collect(g, 3, 2, 0, 11, TeacherConfig::default(), &mut src, &dir).unwrap();
    assert_eq!(got.corrected.len(), 2);

    // Every chunk after an episode's first was guided, the rows due before its start fully,
    // and those rows end exactly at their guide (the chunk before at the same times).
    let (check, kept) = replay(&dir);
    assert!(check.refused.is_empty(), "{:?}", check.refused);
    assert!(check.checked >= 16, "{check:?}");
    assert!(check.worst <= 1e-5, "{check:?}");
    let guided: Vec<&CorrectionSample> = kept.iter().filter(|j| j.chunk_seq > 1).collect();
    assert!(!guided.is_empty());
    let base = BasePolicy::load(&policy()).unwrap();
    for j in &guided {
        assert_eq!(
            j.guide_weights.len(),
            shm_types::dims::H_PRED,
            "{}",
            j.chunk_seq
        );
        assert_eq!(j.guide_weights[0], 1.0, "chunk {}", j.chunk_seq);
        // The position (the recorded rotation is re-orthonormalised on the wire).
        let row0 = base.actions.normalize(&j.a_base[0]);
        let off = row0[..3]
            .iter()
            .zip(&j.guide[0][..3])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(
            off <= 1e-4,
            "chunk {}: row 0 is {off} from its guide",
            j.chunk_seq
        );
    }
    assert!(
        kept.iter()
            .filter(|j| j.chunk_seq == 1)
            .all(|j| j.guide_weights.is_empty()),
        "an episode's first chunk has nothing to follow"
    );

    // A guide that is not the one the chunk was sampled under is found by the replay.
    let bad = got.corrected[0].1.clone();
    tamper_guide(&bad, 4);
    let (check, _) = replay(&dir);
    assert_eq!(check.refused.len(), 1, "{:?}", check.refused);
    assert_eq!(
        (&check.refused[0].episode, check.refused[0].chunk_seq),
        (&bad, 4)
    );
}
