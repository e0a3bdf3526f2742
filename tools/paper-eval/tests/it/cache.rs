use paper_eval::cache::Cache;

#[test]
fn a_stage_runs_once_per_key_and_a_damaged_file_is_recomputed() {
    let tmp = tempfile::tempdir().unwrap();
    let mut runs = 0;
    let mut stage = |cache: &mut Cache, key: u32| {
        cache
            .stage("s", &key, || {
                runs += 1;
                Ok(vec![key; 3])
            })
            .unwrap()
    };
    let mut c = Cache::new(tmp.path()).unwrap();
    assert_eq!(stage(&mut c, 1), vec![1, 1, 1]);
    let mut c = Cache::new(tmp.path()).unwrap();
    assert_eq!(stage(&mut c, 1), vec![1, 1, 1]);
    assert!(c.times()[0].cached);
    assert_eq!(stage(&mut c, 2), vec![2, 2, 2], "another key recomputes");
    std::fs::write(tmp.path().join("s.json"), b"{ truncated").unwrap();
    assert_eq!(stage(&mut c, 2), vec![2, 2, 2], "a damaged file recomputes");
    drop(c);
    assert_eq!(runs, 3);
}

#[test]
fn a_failing_stage_leaves_no_file_and_names_itself() {
    let tmp = tempfile::tempdir().unwrap();
    let mut c = Cache::new(tmp.path()).unwrap();
    let e = c
        .stage::<_, u32>("broken", &0, || anyhow::bail!("no"))
        .unwrap_err();
    assert!(format!("{e:#}").contains("stage broken"), "{e:#}");
    assert!(!tmp.path().join("broken.json").exists());
}
