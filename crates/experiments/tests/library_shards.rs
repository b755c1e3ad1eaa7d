//! A library built by shards that share an output directory, then merged,
//! is the single-process library: every point is solved from the start the
//! continuation gives it in one process.

use std::path::Path;
use std::time::Duration;

use experiments::Quiet;
use experiments::library::{self, Checkpoints, Shard};

/// The golden comparison's 2 x 2 grid: a seed, two points of ring 1 that
/// start from it (one a speed step, one a slope step away) and the point of
/// ring 2, which starts from the nearer of them.
fn config() -> experiments::config::Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/golden/library.toml");
    experiments::load_config(Some(&path)).expect("the golden library config")
}

/// The library file as JSON without its wall times and creation time.
fn without_timings(lib: &experiments::artifact::LibraryFile) -> serde_json::Value {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                m.retain(|k, _| !matches!(k.as_str(), "seconds" | "profile" | "created_unix"));
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v = serde_json::to_value(lib).expect("a library serialises");
    strip(&mut v);
    v
}

#[test]
fn two_shards_merged_equal_the_single_process_build() {
    let cfg = config();
    let single = library::build(&cfg, &Quiet, None).expect("single-process build");
    let dir = tempfile::tempdir().expect("temporary directory");
    let reports: Vec<library::ShardReport> = std::thread::scope(|s| {
        let runs: Vec<_> = (1..=2)
            .map(|index| {
                let (cfg, dir) = (&cfg, dir.path());
                s.spawn(move || {
                    let cp = Checkpoints::open(dir, cfg).expect("checkpoints");
                    let shard = Shard { index, count: 2 };
                    library::build_shard(cfg, shard, &cp, Duration::from_secs(120), &Quiet).expect("shard")
                })
            })
            .collect();
        runs.into_iter().map(|r| r.join().expect("the shard's thread")).collect()
    });
    assert!(reports.iter().all(|r| r.remaining == 0 && r.waiting_for.is_empty()), "{reports:?}");
    assert_eq!(reports.iter().map(|r| r.solved).sum::<usize>(), 4, "each point solved once: {reports:?}");
    // shard 1 owns the seed, which every point of shard 2 starts from
    assert!(reports[1].read >= 1, "{reports:?}");
    let merged = library::merge(&cfg, &Checkpoints::open(dir.path(), &cfg).expect("checkpoints")).expect("merge");
    assert_eq!(merged.gaits.len(), 4);
    assert_eq!(without_timings(&merged), without_timings(&single));
}

#[test]
fn a_shard_that_cannot_wait_stops_with_its_points_open_and_the_merge_names_the_missing_ones() {
    let cfg = config();
    let dir = tempfile::tempdir().expect("temporary directory");
    let cp = Checkpoints::open(dir.path(), &cfg).expect("checkpoints");
    // shard 2 of 2 owns no seed: every point of it starts from shard 1's seed
    let r = library::build_shard(&cfg, Shard { index: 2, count: 2 }, &cp, Duration::ZERO, &Quiet).expect("shard 2");
    assert_eq!((r.solved, r.read, r.remaining), (0, 0, 2), "{r:?}");
    assert_eq!(r.waiting_for, vec![(0.5, 0.0)]);
    let err = library::merge(&cfg, &cp).expect_err("nothing solved");
    let msg = format!("{err:#}");
    assert!(
        msg.contains("1 of the 4 grid points") && msg.contains("(0.5, 0.0)") && msg.contains("3 that start"),
        "{msg}"
    );
    assert!(matches!(err, experiments::Error::BadInput(_)));
}

#[test]
fn shards_are_parsed_as_i_of_n_and_own_every_nth_point() {
    let s: Shard = "2/3".parse().expect("2/3");
    assert_eq!(s, Shard { index: 2, count: 3 });
    assert_eq!((0..7).filter(|k| s.owns(*k)).collect::<Vec<_>>(), vec![1, 4]);
    for bad in ["0/2", "3/2", "1", "a/b", "1/0", ""] {
        let err = bad.parse::<Shard>().expect_err(bad);
        assert!(format!("{err}").contains(&format!("`{bad}`")), "{err}");
    }
}

#[test]
fn the_fallback_continuation_is_refused_by_shards_and_merges() {
    let mut cfg = config();
    cfg.library.continuation = experiments::config::Continuation::Fallback;
    let dir = tempfile::tempdir().expect("temporary directory");
    let cp = Checkpoints::open(dir.path(), &cfg).expect("checkpoints");
    let err =
        library::build_shard(&cfg, Shard { index: 1, count: 2 }, &cp, Duration::ZERO, &Quiet).expect_err("fallback");
    assert!(format!("{err}").contains("continuation = \"always\""), "{err}");
    assert!(library::merge(&cfg, &cp).is_err());
}
