//! The command line end to end: `optimize` writes a gait file with its
//! schema; each `evaluate` command runs on a short horizon and writes its
//! artifact, CSVs and figures; a missing or stale gait file is refused with
//! exit code 2 and the advice to run `cargo xtask optimize`; bad
//! configurations are refused naming the key; the default configuration
//! round-trips.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn xtask(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask")).args(args).output().expect("run xtask")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// One `cargo xtask optimize` per test binary, into a temporary directory.
fn optimized() -> &'static Path {
    static DIR: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, p) = DIR.get_or_init(|| {
        let d = tempfile::tempdir().expect("temporary directory");
        let p = d.path().to_path_buf();
        let o = xtask(&["optimize", "--quiet", "--out", p.to_str().expect("utf-8 path")]);
        assert!(o.status.success(), "optimize failed: {}", stderr(&o));
        (d, p)
    });
    p
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).expect("valid JSON")
}

#[test]
fn optimize_writes_the_gait_file_with_its_schema_and_figures() {
    let dir = optimized();
    let g = json(&dir.join("gait.json"));
    assert_eq!(g["schema"], "gait/2");
    assert_eq!(g["collocation"]["status"], "converged");
    assert_eq!(g["ddp"]["status"], "converged");
    let n = g["ddp"]["controls"].as_array().expect("controls").len();
    assert_eq!(n, 100);
    assert_eq!(g["ddp"]["states"].as_array().expect("states").len(), n + 1);
    assert_eq!(g["ddp"]["gains"].as_array().expect("gains").len(), n);
    assert!(g["period"].as_f64().expect("period") > 0.3);
    // the multi-start keeps the best optimum at 0.5 m/s (J = 7.178630, one
    // swing-knee flexion) and lists every start under the optimum it reached
    let j = g["collocation"]["cost"].as_f64().expect("cost");
    assert!(j <= 7.178630 * (1.0 + 1e-6), "stage 1 stopped at J = {j}");
    let optima = g["collocation"]["local_optima"].as_array().expect("local optima");
    assert_eq!(optima[0]["cost"].as_f64(), Some(j), "the best optimum is the one kept");
    assert_eq!(optima[0]["swing_pattern"], "swing knee flexes once");
    let starts: usize = optima.iter().map(|o| o["starts"].as_array().expect("starts").len()).sum();
    assert_eq!(starts, 4, "{optima:?}");
    for f in ["fig2a", "fig2b", "fig2c", "fig2d"] {
        for ext in ["svg", "png"] {
            let p = dir.join(format!("{f}.{ext}"));
            assert!(std::fs::metadata(&p).map(|m| m.len() > 1000).unwrap_or(false), "{} missing", p.display());
        }
    }
    let csv = std::fs::read_to_string(dir.join("gait.csv")).expect("gait.csv");
    assert_eq!(csv.lines().count(), n + 2, "header and N + 1 rows");
    // no temporary files are left behind by the atomic writer
    for e in std::fs::read_dir(dir).expect("dir") {
        let name = e.expect("entry").file_name().to_string_lossy().into_owned();
        assert!(!name.contains(".tmp"), "left over {name}");
    }
}

fn evaluate(which: &str, extra: &[&str]) -> (Output, tempfile::TempDir) {
    let src = optimized();
    let dir = tempfile::tempdir().expect("temporary directory");
    let out = dir.path();
    let gait = src.join("gait.json");
    let mut args = vec!["evaluate", which, "--quiet", "--gait", gait.to_str().expect("utf-8"), "--out"];
    args.push(out.to_str().expect("utf-8"));
    args.extend_from_slice(extra);
    (xtask(&args), dir)
}

#[test]
fn evaluate_push_writes_its_artifact() {
    let (o, dir) = evaluate("push", &["--horizon", "4"]);
    // the default controller survives the paper's 30 N s push by the physical
    // test (its limit is about 40 N s) and the literal Euclidean rule does not
    // (about 2 N s), nor the paper's method taken literally
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = dir.path();
    let a = json(&out.join("evaluate-push.json"));
    assert_eq!(a["schema"], "evaluate-push/3");
    assert_eq!(a["default_controller"], "phase-interpolated");
    assert_eq!(a["paper_pd_controller"], "pd");
    assert_eq!(a["impulse"], 30.0);
    let cases = a["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 9, "every controller and the paper's literal method");
    for c in cases {
        assert!(c["torque_cost"].as_f64().expect("torque cost") > 0.0);
        assert!(c["survived"].is_boolean() && c["survived_pinned_foot"].is_boolean());
        // a run that ended on a broken limit names it, and its pinned-foot twin is judged apart
        assert_eq!(
            c["broken_limit"].is_object(),
            !c["survived"].as_bool().unwrap()
                && c["fall_reason"].as_str().is_some_and(|r| r.contains("beyond its bound"))
        );
        // the robot's actuators saturate at 300 N m whatever is commanded
        let applied = c["peak_applied_torque"].as_f64().expect("applied peak");
        assert!(applied <= 300.0 + 1e-9 && applied <= c["peak_commanded_torque"].as_f64().expect("commanded"));
    }
    let case = |name: &str| cases.iter().find(|c| c["controller"] == name).expect("the controller ran");
    assert_eq!(case("phase-interpolated")["survived"], true);
    assert_eq!(case("paper-euclidean")["survived"], false);
    assert!(case("paper-euclidean")["fall_reason"].as_str().is_some_and(|r| !r.is_empty()));
    assert_eq!(case("paper-literal")["survived"], false);
    for f in ["fig3a.svg", "fig3a.png", "fig3b.svg", "fig3b.png", "evaluate-push-phase-interpolated.csv"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
}

#[test]
fn evaluate_incline_writes_its_artifact() {
    let (o, dir) = evaluate("incline", &["--horizon", "3", "--degrees", "10"]);
    // the default controller walks onto the paper's 10 degrees within its
    // physical limits; the Euclidean rule does not
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = dir.path();
    let a = json(&out.join("evaluate-incline.json"));
    assert_eq!(a["schema"], "evaluate-incline/3");
    assert_eq!(a["degrees"], 10.0);
    assert!(a["ground"].as_str().is_some_and(|g| g.contains("bending into the slope")), "{}", a["ground"]);
    let cases = a["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 9);
    let case = |name: &str| cases.iter().find(|c| c["controller"] == name).expect("the controller ran");
    assert_eq!(case("phase-interpolated")["survived"], true);
    assert_eq!(case("paper-euclidean")["survived"], false);
    for f in ["fig4a.svg", "fig4a.png", "fig4b.svg", "fig4b.png", "evaluate-incline-pd.csv"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
}

#[test]
fn evaluate_pd_writes_the_table_and_the_limits() {
    let (o, dir) = evaluate("pd", &["--horizon", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let a = json(&dir.path().join("evaluate-pd.json"));
    assert_eq!(a["schema"], "evaluate-pd/3");
    assert_eq!(a["default_controller"], "phase-interpolated");
    assert_eq!(a["paper_pd_controller"], "pd");
    assert_eq!(a["horizon"], 2.0);
    let cases = a["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 27, "three cases for eight controllers and the paper's literal method");
    for key in ["max_push", "max_incline", "max_push_pinned_foot", "max_incline_pinned_foot"] {
        for c in ["pd", "pd+ff", "pd-reset", "pd-reset+ff", "paper-literal"] {
            assert!(a[key][c].is_object(), "{key} {c}");
        }
    }
    // the PD servos again without the torque limit: their cases and limits
    let free = &a["no_torque_limit"];
    assert_eq!(free["cases"].as_array().expect("cases").len(), 12);
    assert!(free["cases"].as_array().unwrap().iter().all(|c| c["torque_limit"].is_null()));
    assert!(cases.iter().all(|c| c["torque_limit"] == 300.0));
    assert!(free["max_push_pinned_foot"]["pd"].is_object());
    // the goals, each with what was measured
    let goals = a["goals"].as_array().expect("goals");
    assert!(goals.len() >= 6 && goals.iter().all(|g| g["met"].is_boolean() && g["measured"].is_string()));
    // the table's columns are the cases of the variants they name
    let cost = |case: &str, c: &serde_json::Value| {
        cases.iter().find(|r| r["case"] == case && r["controller"] == *c).expect("case")["torque_cost"].as_f64()
    };
    let (default, pd) = (&a["default_controller"], &a["paper_pd_controller"]);
    let survived = |case: &str, c: &serde_json::Value| {
        cases.iter().find(|r| r["case"] == case && r["controller"] == *c).expect("case")["survived"] == true
    };
    for case in ["normal", "push-5", "incline-3"] {
        let (d, p) = (cost(case, default).expect("cost"), cost(case, pd).expect("cost"));
        assert!(survived(case, default), "{case}: the default survives");
        assert!(
            !survived(case, pd) || p > d,
            "{case}: the PD servo survives at less than the default ({p} against {d})"
        );
    }
}

#[test]
fn a_push_the_default_controller_cannot_take_exits_1_and_keeps_the_artifact() {
    // 300 N s is beyond every controller's limit (the sweep stops at 120)
    let (o, dir) = evaluate("push", &["--horizon", "4", "--impulse", "300"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("did not survive the 300 N s push"), "{}", stderr(&o));
    let a = json(&dir.path().join("evaluate-push.json"));
    let default = &a["default_controller"];
    let case = a["cases"].as_array().expect("cases").iter().find(|c| c["controller"] == *default).expect("default");
    assert_eq!(case["survived"], false);
    assert!(case["fall_time"].as_f64().is_some_and(|t| t > 1.0 && t < 4.0), "it falls after the push at 1.33 s");
}

#[test]
fn a_missing_or_stale_gait_file_exits_2_and_says_to_optimize() {
    let dir = tempfile::tempdir().expect("temporary directory");
    let missing = dir.path().join("nothing.json");
    let stale = dir.path().join("stale.json");
    std::fs::write(&stale, r#"{"schema": "gait/0", "robot": "biped5"}"#).expect("write");
    let foreign = dir.path().join("foreign.json");
    std::fs::write(&foreign, r#"{"schema": "config/3"}"#).expect("write");
    for which in ["push", "incline", "pd"] {
        for f in [&missing, &stale, &foreign] {
            let o = xtask(&[
                "evaluate",
                which,
                "--gait",
                f.to_str().expect("utf-8"),
                "--out",
                dir.path().to_str().expect("utf-8"),
            ]);
            assert_eq!(o.status.code(), Some(2), "{which} {}: {}", f.display(), stderr(&o));
            assert!(stderr(&o).contains("cargo xtask optimize"), "{}", stderr(&o));
        }
    }
}

#[test]
fn the_default_configuration_round_trips() {
    let o = xtask(&["config", "--print-default"]);
    assert!(o.status.success());
    let dir = tempfile::tempdir().expect("temporary directory");
    let p = dir.path().join("default.toml");
    std::fs::write(&p, &o.stdout).expect("write");
    let checked = xtask(&["config", "--check", p.to_str().expect("utf-8")]);
    assert!(checked.status.success(), "{}", stderr(&checked));
    // the resolved configuration of the printed defaults is the default
    assert_eq!(String::from_utf8_lossy(&checked.stdout), experiments::config::Config::default().to_toml());
    let missing = xtask(&["config", "--check", dir.path().join("absent.toml").to_str().expect("utf-8")]);
    assert_eq!(missing.status.code(), Some(2), "a missing file is bad input");
    std::fs::write(dir.path().join("empty.toml"), "").expect("write");
    let empty = xtask(&["config", "--check", dir.path().join("empty.toml").to_str().expect("utf-8")]);
    assert!(empty.status.success());
    assert_eq!(empty.stdout, checked.stdout, "an empty file and the printed defaults resolve alike");
}

#[test]
fn bad_configurations_are_refused_naming_the_key() {
    let dir = tempfile::tempdir().expect("temporary directory");
    let p = dir.path().join("c.toml");
    for (body, needles) in [
        ("[robot]\ngravty = 9.8\n", vec!["gravty"]),
        ("[robot.calf]\nmas = 7.0\n", vec!["mas"]),
        ("[robot.calf]\nmass = \"heavy\"\n", vec!["mass", "string"]),
        ("[robot.calf]\nmass = -1.0\n", vec!["calf.mass", "positive"]),
        ("[robot.calf]\nmass = nan\n", vec!["calf.mass", "NaN"]),
        ("[bounds]\njoint_lower = [0.5, 0, 0, 0, 0]\njoint_upper = [-0.5, 1, 1, 1, 1]\n", vec!["joint_lower[0]"]),
        ("[ddp]\ngrid = 30\n", vec!["ddp.grid"]),
        ("[ddp.solver]\nmax_iterations = 1.5\n", vec!["max_iterations"]),
        ("[nonsense]\nx = 1\n", vec!["nonsense"]),
        ("[library]\ncontinuation = \"sometimes\"\n", vec!["library.continuation", "fallback"]),
        ("[library]\nspeed_change_rate = 0.0\n", vec!["library.speed_change_rate"]),
        ("[library]\ninterpolation_step = -0.01\n", vec!["library.interpolation_step"]),
    ] {
        std::fs::write(&p, body).expect("write");
        for args in [vec!["config", "--check"], vec!["optimize", "--quiet", "--config"]] {
            let mut a = args.clone();
            a.push(p.to_str().expect("utf-8"));
            if a[0] == "optimize" {
                a.extend_from_slice(&["--out", dir.path().to_str().expect("utf-8")]);
            }
            let o = xtask(&a);
            assert_eq!(o.status.code(), Some(2), "{body:?} with {args:?}: {}", stderr(&o));
            let e = stderr(&o);
            for n in &needles {
                assert!(e.contains(n), "{body:?}: message {e:?} lacks {n:?}");
            }
            assert!(!e.contains("panicked"), "{e}");
        }
    }
}

#[test]
fn non_finite_and_out_of_range_flags_exit_2_naming_the_flag() {
    let gait = optimized().join("gait.json");
    let dir = tempfile::tempdir().expect("temporary directory");
    let out = dir.path().to_str().expect("utf-8");
    for (which, flag, value) in [
        ("push", "--impulse", "NaN"),
        ("push", "--impulse", "-inf"),
        ("push", "--impulse", "1e9"),
        ("push", "--at", "inf"),
        ("push", "--at", "-1"),
        ("push", "--duration", "0"),
        ("push", "--horizon", "nan"),
        ("incline", "--degrees", "NaN"),
        ("incline", "--degrees", "90"),
        ("pd", "--horizon", "-3"),
    ] {
        let arg = format!("{flag}={value}");
        let o = xtask(&["evaluate", which, "--gait", gait.to_str().expect("utf-8"), "--out", out, &arg]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{which} {flag} {value}: {err}");
        assert!(err.contains(flag), "{which} {flag} {value}: {err}");
        assert!(!err.contains("panicked") && !err.contains("backtrace"), "{err}");
    }
}

#[test]
fn a_second_run_into_a_directory_in_use_exits_2_naming_the_holder() {
    let gait = optimized().join("gait.json");
    let dir = tempfile::tempdir().expect("temporary directory");
    let lock = dir.path().join(".xtask.lock");
    let run = || {
        xtask(&[
            "evaluate",
            "push",
            "--quiet",
            "--horizon",
            "0.5",
            "--gait",
            gait.to_str().expect("utf-8"),
            "--out",
            dir.path().to_str().expect("utf-8"),
        ])
    };
    // held by a live process (this test)
    let me = std::process::id();
    std::fs::write(&lock, me.to_string()).expect("write");
    let o = run();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains(&format!("process {me}")), "{}", stderr(&o));
    assert!(!dir.path().join("evaluate-push.json").exists(), "nothing written into a directory in use");
    // a stale lock (no such process) is taken over, and released at the end
    std::fs::write(&lock, "4000000000").expect("write");
    let o = run();
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    assert!(dir.path().join("evaluate-push.json").exists());
    assert!(!lock.exists(), "the lock is released");
}
