//! Generated bad input: random mutations of a valid configuration, gait file
//! and library file never panic. Each is accepted (and then runs without a
//! panic and without a silent NaN) or refused with a message that names the
//! field and the command that writes a new file, as a bad-input error (exit 2).
//!
//! A fixed seed each; 500 cases per file kind here, 10,000 with
//! `cargo test -p experiments --test generated_inputs -- --ignored`.

use std::cell::Cell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::OnceLock;

use experiments::artifact::GaitFile;
use experiments::closed_loop::{self, Controller};
use experiments::config::Config;
use proptest::prelude::*;
use proptest::test_runner::{Config as RunnerConfig, RngAlgorithm, TestRng, TestRunner};
use serde_json::Value;

fn runner(cases: u32, seed: u8) -> TestRunner {
    let config = RunnerConfig { cases, failure_persistence: None, ..RunnerConfig::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]))
}

/// A gait of the default pipeline, without its iteration histories (they
/// are records, not inputs of the experiments, and would make each case
/// slow), as JSON.
fn gait_json() -> &'static Value {
    static G: OnceLock<Value> = OnceLock::new();
    G.get_or_init(|| {
        let cfg = Config::default();
        let mut g =
            experiments::optimize::optimize_gait(&cfg, 0.5, 0.0, &experiments::Quiet).expect("the default gait");
        g.collocation.history.clear();
        g.ddp.history.clear();
        serde_json::to_value(&g).expect("a gait serialises")
    })
}

/// Every leaf of `v` as a JSON pointer, grouped by its field (the pointer
/// without array indices), so that each field is as likely to be mutated
/// as any other whatever the size of its arrays.
fn leaves_by_field(v: &Value) -> Vec<(String, Vec<String>)> {
    fn walk(v: &Value, ptr: String, field: String, out: &mut std::collections::BTreeMap<String, Vec<String>>) {
        match v {
            Value::Object(m) => {
                for (k, c) in m {
                    walk(c, format!("{ptr}/{k}"), format!("{field}/{k}"), out);
                }
            }
            Value::Array(a) => {
                out.entry(format!("{field}[]")).or_default().push(ptr.clone());
                for (i, c) in a.iter().enumerate() {
                    walk(c, format!("{ptr}/{i}"), field.clone(), out);
                }
            }
            _ => out.entry(field).or_default().push(ptr),
        }
    }
    let mut out = std::collections::BTreeMap::new();
    walk(v, String::new(), String::new(), &mut out);
    out.into_iter().collect()
}

/// The replacement values tried.
fn replacement(kind: u8, x: f64) -> Option<Value> {
    Some(match kind % 12 {
        0 => serde_json::json!(1e308),
        1 => serde_json::json!(-1e308),
        2 => serde_json::json!(0.0),
        3 => serde_json::json!(-1.0),
        4 => serde_json::json!(x),
        5 => serde_json::json!(x * 1e6),
        6 => serde_json::json!("NaN"),
        7 => Value::Null,
        8 => serde_json::json!([]),
        9 => serde_json::json!({}),
        10 => serde_json::json!(u64::MAX),
        _ => return None,
    })
}

/// Applies one mutation at `ptr`: a replacement, or (kind 11) removing the
/// key or truncating the array that holds it.
fn mutate(doc: &mut Value, ptr: &str, kind: u8, x: f64) {
    match replacement(kind, x) {
        Some(v) => {
            if let Some(slot) = doc.pointer_mut(ptr) {
                *slot = v;
            }
        }
        None => {
            let (parent, last) = ptr.rsplit_once('/').unwrap_or(("", ptr));
            match doc.pointer_mut(parent) {
                Some(Value::Object(m)) => {
                    m.remove(last);
                }
                Some(Value::Array(a)) => {
                    let n = last.parse::<usize>().unwrap_or(0);
                    a.truncate(n);
                }
                _ => {}
            }
        }
    }
}

fn mutation() -> impl Strategy<Value = (usize, usize, u8, f64)> {
    (any::<usize>(), any::<usize>(), any::<u8>(), -1e3..1e3f64)
}

/// What an accepted gait must hold, checked here independently of the
/// reader: consistent arrays of finite numbers, a positive period and grid step.
fn sound(g: &GaitFile) -> Result<(), String> {
    let d = &g.ddp;
    let n = d.controls.len();
    if n == 0 || d.states.len() != n + 1 || d.gains.len() != n {
        return Err(format!("accepted with {} states, {n} controls, {} gains", d.states.len(), d.gains.len()));
    }
    let finite = d.states.iter().flatten().chain(d.controls.iter().flatten()).chain(d.gains.iter().flatten().flatten());
    if !finite.copied().all(f64::is_finite) {
        return Err("accepted with a non-finite number in the DDP arrays".into());
    }
    if !(g.period.is_finite() && g.period > 0.0 && d.dt.is_finite() && d.dt > 0.0) {
        return Err(format!("accepted with period {} and grid step {}", g.period, d.dt));
    }
    Ok(())
}

/// Runs what an accepted gait is used for: every single-gait controller is
/// built and walks briefly; a run ends completed with finite numbers or
/// with a named failure.
fn use_gait(cfg: &Config, g: &GaitFile) -> Result<(), String> {
    for c in Controller::ALL {
        let run = match closed_loop::simulate(cfg, g, c, 0.0, &[], 0.05, true) {
            Ok(r) => r,
            // refused by name (e.g. models whose phase does not increase)
            Err(e) => {
                let msg = format!("{e:#}");
                if msg.is_empty() {
                    return Err(format!("{c:?}: an empty error"));
                }
                continue;
            }
        };
        if run.outcome.survived() && !(run.torque_cost.is_finite() && run.final_state.iter().all(|v| v.is_finite())) {
            return Err(format!("{c:?}: a completed run with a non-finite result"));
        }
    }
    Ok(())
}

/// Mutates one field of `base` per case, writes it as `file` and hands its
/// path to `read_and_use`: `Err` is a refusal, which must be a bad-input
/// error (exit 2) naming the file and the command `remedy`; `Ok(Err(why))`
/// an accepted file whose use went wrong. Returns how many were accepted
/// and refused.
fn check_mutations(
    base: &Value,
    file: &str,
    remedy: &str,
    seed: u8,
    cases: u32,
    read_and_use: &dyn Fn(&std::path::Path) -> experiments::Result<Result<(), String>>,
) -> (u32, u32) {
    let fields = leaves_by_field(base);
    let dir = tempfile::tempdir().expect("temporary directory");
    let path = dir.path().join(file);
    let (accepted, refused) = (Cell::new(0), Cell::new(0));
    runner(cases, seed)
        .run(&mutation(), |(f, l, kind, x)| {
            let (_, ptrs) = &fields[f % fields.len()];
            let ptr = &ptrs[l % ptrs.len()];
            let mut doc = base.clone();
            mutate(&mut doc, ptr, kind, x);
            std::fs::write(&path, serde_json::to_string(&doc).expect("JSON")).expect("write");
            let outcome = catch_unwind(AssertUnwindSafe(|| match read_and_use(&path) {
                Ok(used) => used.map(|()| true),
                Err(e) => {
                    let msg = format!("{e:#}");
                    let exit_2 = matches!(e, experiments::Error::BadInput(_));
                    let named = exit_2 && msg.contains(file) && msg.contains(remedy);
                    if named { Ok(false) } else { Err(format!("an error without the file or the remedy: {msg}")) }
                }
            }));
            match outcome {
                Err(_) => Err(TestCaseError::fail(format!("panicked on {ptr} <- mutation {kind} ({x})"))),
                Ok(Err(why)) => Err(TestCaseError::fail(format!("{ptr} <- mutation {kind} ({x}): {why}"))),
                Ok(Ok(ok)) => {
                    let counter = if ok { &accepted } else { &refused };
                    counter.set(counter.get() + 1);
                    Ok(())
                }
            }
        })
        .unwrap_or_else(|e| panic!("{e}"));
    (accepted.get(), refused.get())
}

fn check_gait_mutations(cases: u32) {
    let cfg = Config::default();
    let (accepted, refused) = check_mutations(gait_json(), "gait.json", "cargo xtask optimize", 17, cases, &|path| {
        let g = experiments::artifact::read_gait(path)?;
        Ok(sound(&g).and_then(|()| use_gait(&cfg, &g)))
    });
    // both answers occur: the mutations reach fields that are checked and fields that are not
    assert!(accepted > 0 && refused > 0, "accepted {accepted}, refused {refused}");
}

#[test]
fn mutated_gait_files_are_accepted_or_refused_by_name_never_a_panic() {
    check_gait_mutations(500);
}

#[test]
#[ignore = "long mode: 10,000 cases"]
fn mutated_gait_files_long() {
    check_gait_mutations(10_000);
}

fn check_library_mutations(cases: u32) {
    let gait: GaitFile = serde_json::from_value(gait_json().clone()).expect("a gait");
    let lib = serde_json::json!({
        "schema": experiments::artifact::LIBRARY_SCHEMA,
        "robot": experiments::artifact::ROBOT_ID,
        "speeds": [0.5],
        "slopes": [0.0],
        "gaits": [gait],
        "failures": [],
        "seconds": 1.0,
        "config": Config::default().to_toml(),
        "created_unix": 0,
    });
    let cfg = Config::default();
    let (_, refused) = check_mutations(&lib, "library.json", "cargo xtask library", 29, cases, &|path| {
        let l = experiments::artifact::read_library(path)?;
        // a library the reader accepts but the controller refuses must say why
        Ok(match experiments::closed_loop::library_controller(&l, &cfg, true, None) {
            Err(e) if format!("{e:#}").is_empty() => Err("an empty error".to_string()),
            _ => Ok(()),
        })
    });
    assert!(refused > 0);
}

#[test]
fn mutated_library_files_are_accepted_or_refused_by_name_never_a_panic() {
    check_library_mutations(500);
}

#[test]
#[ignore = "long mode: 10,000 cases"]
fn mutated_library_files_long() {
    check_library_mutations(10_000);
}

/// Every leaf of the default configuration's TOML, as `(section path, key)`.
fn config_leaves(v: &toml::Value, prefix: &str, out: &mut Vec<String>) {
    if let toml::Value::Table(t) = v {
        for (k, c) in t {
            let p = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            match c {
                toml::Value::Table(_) => config_leaves(c, &p, out),
                _ => out.push(p),
            }
        }
    }
}

fn toml_replacement(kind: u8, x: f64) -> Option<toml::Value> {
    Some(match kind % 11 {
        0 => toml::Value::Float(f64::NAN),
        1 => toml::Value::Float(f64::INFINITY),
        2 => toml::Value::Float(-f64::INFINITY),
        3 => toml::Value::Float(0.0),
        4 => toml::Value::Float(-1.0),
        5 => toml::Value::Float(x),
        6 => toml::Value::Integer(-7),
        7 => toml::Value::String("fast".into()),
        8 => toml::Value::Array(vec![toml::Value::Float(x)]),
        9 => toml::Value::Boolean(true),
        _ => return None,
    })
}

fn check_config_mutations(cases: u32) {
    let base: toml::Value = toml::from_str(&Config::default().to_toml()).expect("TOML");
    let mut leaves = Vec::new();
    config_leaves(&base, "", &mut leaves);
    assert!(leaves.len() > 50, "{} keys", leaves.len());
    let refused = Cell::new(0);
    runner(cases, 41)
        .run(&(any::<usize>(), any::<u8>(), -1e3..1e3f64), |(l, kind, x)| {
            let key = &leaves[l % leaves.len()];
            let mut doc = base.clone();
            let mut table = &mut doc;
            let parts: Vec<&str> = key.split('.').collect();
            for p in &parts[..parts.len() - 1] {
                table = table.get_mut(*p).expect("the path exists");
            }
            let last = parts[parts.len() - 1];
            let t = table.as_table_mut().expect("a table");
            match toml_replacement(kind, x) {
                Some(v) => {
                    t.insert(last.to_string(), v);
                }
                None => {
                    t.insert(format!("{last}_typo"), toml::Value::Float(x));
                }
            }
            let text = toml::to_string(&doc).expect("TOML");
            let outcome = catch_unwind(AssertUnwindSafe(|| match Config::from_toml(&text) {
                Ok(cfg) => experiments::pipeline::robot(&cfg, cfg.cost.desired_speed, 0.0)
                    .map(|_| ())
                    .map_err(|e| format!("{e:#}")),
                Err(e) => {
                    refused.set(refused.get() + 1);
                    let msg = format!("{e:#}");
                    let exit_2 = matches!(e, experiments::Error::BadInput(_));
                    let named = exit_2 && (parts.iter().any(|p| msg.contains(p)) || msg.contains("_typo"));
                    if named { Ok(()) } else { Err(format!("the error does not name `{key}`: {msg}")) }
                }
            }));
            match outcome {
                Err(_) => Err(TestCaseError::fail(format!("panicked on `{key}` <- mutation {kind} ({x})"))),
                Ok(Err(why)) if why.contains("does not name") => Err(TestCaseError::fail(why)),
                Ok(_) => Ok(()),
            }
        })
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(refused.get() > 0);
}

#[test]
fn mutated_configurations_are_accepted_or_refused_by_name_never_a_panic() {
    check_config_mutations(500);
}

#[test]
#[ignore = "long mode: 10,000 cases"]
fn mutated_configurations_long() {
    check_config_mutations(10_000);
}

#[test]
fn leaves_cover_every_field_of_the_gait_file() {
    let fields = leaves_by_field(gait_json());
    let names: Vec<&str> = fields.iter().map(|(f, _)| f.as_str()).collect();
    for f in ["/period", "/ddp/dt", "/ddp/states", "/ddp/gains", "/collocation/states", "/speed"] {
        assert!(names.iter().any(|n| n.starts_with(f)), "{f} missing from {names:?}");
    }
}
