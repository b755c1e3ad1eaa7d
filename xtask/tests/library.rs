//! The gait library end to end: a 2 x 2 library is built by continuation and
//! every grid point is either kept or reported; a one-gait library's
//! controller behaves exactly like the single-gait controller in every
//! experiment of `evaluate compare`; a corrupted or mismatched library file
//! is refused with exit code 2.

use std::path::Path;
use std::process::{Command, Output};

fn xtask(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask")).args(args).output().expect("run xtask")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("valid JSON")
}

#[test]
fn a_two_by_two_library_keeps_or_reports_every_grid_point() {
    for continuation in ["always", "fallback"] {
        two_by_two(continuation);
    }
}

fn two_by_two(continuation: &str) {
    let d = tempfile::tempdir().expect("temporary directory");
    let cfg = d.path().join("lib.toml");
    let body = format!("[library]\nspeeds = [0.45, 0.55]\nslopes = [0.0, 2.0]\ncontinuation = \"{continuation}\"\n");
    std::fs::write(&cfg, body).expect("write");
    let o = xtask(&["library", "--quiet", "--config", s(&cfg), "--out", s(d.path())]);
    assert!(o.status.success(), "{}", stderr(&o));
    let lib = json(&d.path().join("library.json"));
    assert_eq!(lib["schema"], "library/2");
    let gaits = lib["gaits"].as_array().expect("gaits");
    let failures = lib["failures"].as_array().expect("failures");
    assert_eq!(gaits.len() + failures.len(), 4, "every grid point is kept or reported");
    assert!(gaits.len() >= 2, "{continuation}: most of this easy grid converges: {failures:?}");
    for g in gaits {
        assert_eq!(g["schema"], "gait/2");
        assert_eq!(g["ddp"]["status"], "converged");
        assert!(g["collocation"]["max_violation"].as_f64().expect("violation") <= 1e-8);
        assert_eq!(g["ddp"]["controls"].as_array().expect("controls").len(), 100);
    }
    for f in failures {
        assert!(!f["reason"].as_str().expect("reason").is_empty());
    }
    assert!(d.path().join("library.png").exists() && d.path().join("library.svg").exists());
}

#[test]
fn a_one_gait_library_controller_is_the_single_gait_controller() {
    let d = tempfile::tempdir().expect("temporary directory");
    let out = d.path();
    let o = xtask(&["optimize", "--quiet", "--out", s(out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let cfg = out.join("lib.toml");
    std::fs::write(&cfg, "[library]\nspeeds = [0.5]\nslopes = [0.0]\n").expect("write");
    let o = xtask(&["library", "--quiet", "--config", s(&cfg), "--out", s(out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let gait = out.join("gait.json");
    let lib = out.join("library.json");
    let o = xtask(&[
        "evaluate",
        "compare",
        "--quiet",
        "--gait",
        s(&gait),
        "--library",
        s(&lib),
        "--horizon",
        "3",
        "--out",
        s(out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let a = json(&out.join("evaluate-compare.json"));
    assert_eq!(a["schema"], "evaluate-compare/3");
    assert_eq!(a["default_controller"], "phase-interpolated");
    let rows = a["rows"].as_array().expect("rows");
    let names: Vec<&str> = rows.iter().map(|r| r["controller"].as_str().expect("name")).collect();
    assert_eq!(names, ["single", "library", "pd", "pd+ff", "pd-reset", "pd-reset+ff"]);
    assert_eq!(rows[0]["implementation"], "phase-interpolated", "single is the default controller");
    assert_eq!(rows[1]["implementation"], "library-lookahead");
    let extra = a["extra_rows"].as_array().expect("extra rows");
    let extra_names: Vec<&str> = extra.iter().map(|r| r["controller"].as_str().expect("name")).collect();
    assert_eq!(
        extra_names,
        [
            "paper-literal",
            "single-euclidean",
            "single-scaled",
            "library-nearest",
            "library-euclidean",
            "library-terrain",
            "library-step"
        ]
    );
    // the library controllers are built on the nearest-model rule with the
    // scaled metric: over one gait they are the single gait under that rule
    let row = |name: &str| extra.iter().find(|r| r["controller"] == name).expect("the row");
    let scaled = row("single-scaled");
    for key in ["physical", "pinned_foot", "torque_cost", "survived"] {
        assert_eq!(scaled[key], rows[1][key], "{key}: single-scaled {} vs library {}", scaled[key], rows[1][key]);
        assert!(!rows[2][key].is_null(), "pd has {key}");
    }
    let euclidean = row("single-euclidean");
    assert_eq!(euclidean["torque_cost"], row("library-euclidean")["torque_cost"], "the Euclidean variants agree too");
    for name in ["library-nearest", "library-terrain", "library-step"] {
        assert_eq!(row(name)["physical"][0], scaled["physical"][0], "{name}");
    }
    let basin = a["basin"].as_array().expect("basin");
    assert_eq!(basin.len(), 4);
    assert_eq!(basin[3][1], basin[1][1], "one gait: the per-step library survives the pushes of its single gait");
    assert_eq!(basin[3][1], basin[2][1], "and so does the lookahead");
    assert!(out.join("basin.png").exists());
    // the speed-change run needs flat gaits of several speeds; with one it holds 0.5 m/s
    let o = xtask(&["evaluate", "speed", "--quiet", "--library", s(&lib), "--out", s(out)]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    let sp = json(&out.join("evaluate-speed.json"));
    assert_eq!(sp["schema"], "evaluate-speed/3");
    assert_eq!(sp["vetoed_steps"], 0, "one gait: nothing to pass over");
    assert_eq!(sp["survived"].as_bool(), Some(o.status.success()));
    assert_eq!(sp["gaits"], 1, "nothing to interpolate between with one flat gait");
    let mean_speed = &json(&lib)["gaits"][0]["mean_speed"];
    assert!(mean_speed.as_f64().is_some_and(|v| v > 0.4 && v < 0.5), "{mean_speed}");
    assert!(sp["gait_speeds"].as_array().expect("gait speeds").iter().all(|p| p[1] == *mean_speed));
    assert!(!sp["steps"].as_array().expect("steps").is_empty());
    assert!(out.join("speed-change.png").exists());
}

#[test]
fn corrupted_or_mismatched_libraries_exit_2() {
    let d = tempfile::tempdir().expect("temporary directory");
    let gait = d.path().join("gait.json");
    let o = xtask(&["optimize", "--quiet", "--out", s(d.path())]);
    assert!(o.status.success(), "{}", stderr(&o));
    for (name, body, needle) in [
        ("truncated.json", r#"{"schema": "library/2", "robot": "#, "not valid JSON"),
        ("old.json", r#"{"schema": "library/0"}"#, "schema `library/0`"),
        ("robot.json", r#"{"schema": "library/2", "robot": "compass-gait"}"#, "robot `compass-gait`"),
        ("gait.json", "", "schema `gait/2`"),
    ] {
        let p = d.path().join(name);
        if !body.is_empty() {
            std::fs::write(&p, body).expect("write");
        }
        let o = xtask(&["evaluate", "compare", "--gait", s(&gait), "--library", s(&p), "--out", s(d.path())]);
        assert_eq!(o.status.code(), Some(2), "{name}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{name}: {}", stderr(&o));
        assert!(stderr(&o).contains("cargo xtask library"), "{name}: {}", stderr(&o));
    }
    let missing = d.path().join("none.json");
    let o = xtask(&["evaluate", "push", "--gait", s(&gait), "--library", s(&missing), "--out", s(d.path())]);
    assert_eq!(o.status.code(), Some(2));
    let o = xtask(&["evaluate", "compare", "--gait", s(&gait), "--out", s(d.path())]);
    assert_eq!(o.status.code(), Some(2), "compare without a library is bad input");
}

/// The library without what differs from run to run: timings and dates.
fn without_timings(v: &serde_json::Value) -> serde_json::Value {
    match v {
        serde_json::Value::Object(m) => serde_json::Value::Object(
            m.iter()
                .filter(|(k, _)| !matches!(k.as_str(), "seconds" | "created_unix" | "profile"))
                .map(|(k, x)| (k.clone(), without_timings(x)))
                .collect(),
        ),
        serde_json::Value::Array(a) => serde_json::Value::Array(a.iter().map(without_timings).collect()),
        x => x.clone(),
    }
}

#[test]
fn a_killed_library_build_resumes_and_keeps_the_previous_library() {
    let d = tempfile::tempdir().expect("temporary directory");
    let cfg = d.path().join("lib.toml");
    std::fs::write(&cfg, "[library]\nspeeds = [0.4, 0.5, 0.6]\nslopes = [0.0]\n").expect("write");
    let reference = d.path().join("reference");
    let started = std::time::Instant::now();
    let o = xtask(&["library", "--quiet", "--config", s(&cfg), "--out", s(&reference)]);
    let build_time = started.elapsed().as_secs_f64();
    assert!(o.status.success(), "{}", stderr(&o));
    let expected = without_timings(&json(&reference.join("library.json")));
    assert_eq!(expected["gaits"].as_array().map(Vec::len), Some(3), "the small grid builds");
    assert!(!reference.join("library-checkpoints").exists(), "checkpoints removed after the library is written");

    // a previous library in the directory of the builds that get killed
    let out = d.path().join("killed");
    std::fs::create_dir_all(&out).expect("mkdir");
    std::fs::copy(reference.join("library.json"), out.join("library.json")).expect("copy");
    // kill moments spread over the build's length, from a fixed seed
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut checkpoints_seen = 0;
    for i in 0..20 {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let fraction = (state >> 11) as f64 / (1u64 << 53) as f64;
        let delay = std::time::Duration::from_secs_f64(0.05 + fraction * build_time);
        let mut child = Command::new(env!("CARGO_BIN_EXE_xtask"))
            .args(["library", "--quiet", "--config", s(&cfg), "--out", s(&out)])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("spawn");
        std::thread::sleep(delay);
        let _ = child.kill(); // SIGKILL; the build may have finished already
        let _ = child.wait();
        let now = without_timings(&json(&out.join("library.json")));
        assert_eq!(
            now, expected,
            "kill {i} after {delay:?}: library.json is not the previous (or an equal new) library"
        );
        if out.join("library-checkpoints").exists() {
            checkpoints_seen += 1;
        }
    }
    assert!(checkpoints_seen > 0, "no kill interrupted a build");
    // the resumed build gives the library of the uninterrupted one
    let o = xtask(&["library", "--quiet", "--config", s(&cfg), "--out", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(without_timings(&json(&out.join("library.json"))), expected);
    assert!(!out.join("library-checkpoints").exists());
}

#[test]
fn checkpoints_of_another_configuration_are_refused() {
    let d = tempfile::tempdir().expect("temporary directory");
    let cp = d.path().join("library-checkpoints");
    std::fs::create_dir_all(&cp).expect("mkdir");
    std::fs::write(cp.join("config.toml"), "[library]\nspeeds = [0.9]\n").expect("write");
    let o = xtask(&["library", "--quiet", "--out", s(d.path())]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("another configuration") && stderr(&o).contains("library-checkpoints"),
        "{}",
        stderr(&o)
    );
}
