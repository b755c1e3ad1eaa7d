//! The commented default configuration documents every section and key,
//! from the doc comments of the configuration types.

use experiments::config::{Config, field_docs};

fn keys(table: &toml::Table, prefix: &str, out: &mut Vec<String>) {
    for (k, v) in table {
        let path = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        if let toml::Value::Table(t) = v {
            keys(t, &path, out);
        }
        out.push(path);
    }
}

#[test]
fn every_key_of_the_default_configuration_is_documented() {
    let table: toml::Table = toml::from_str(&Config::default().to_toml()).expect("the default is TOML");
    let mut all = Vec::new();
    keys(&table, "", &mut all);
    assert!(all.len() > 100, "{} keys", all.len());
    let docs = field_docs();
    let missing: Vec<&String> = all.iter().filter(|k| docs.get(*k).is_none_or(|d| d.len() <= 3)).collect();
    assert!(missing.is_empty(), "keys without documentation: {missing:?}");
}

#[test]
fn the_commented_default_is_the_default_and_comments_each_key() {
    let text = Config::default_commented();
    assert_eq!(Config::from_toml(&text).expect("it parses"), Config::default());
    let lines: Vec<&str> = text.lines().collect();
    for (i, line) in lines.iter().enumerate() {
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        assert!(i > 0 && lines[i - 1].starts_with('#'), "no comment above `{t}`");
    }
    // an enum-valued key lists its values
    assert!(text.contains("\"fallback\": Every point from the default guess"), "{text}");
    assert!(!text.contains("\\["), "rustdoc escapes left in the comments");
}

#[test]
fn every_shipped_configuration_parses_and_differs_from_the_default() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("the configs directory")
        .map(|e| e.expect("an entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 3, "{files:?}");
    for f in &files {
        let cfg = experiments::load_config(Some(f)).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert_ne!(cfg, Config::default(), "{} sets nothing", f.display());
    }
}

#[test]
fn the_shipped_paper_literal_configuration_is_the_literal_method_of_the_default() {
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper-literal.toml");
    let literal = experiments::load_config(Some(&file)).expect("configs/paper-literal.toml");
    assert_eq!(literal, Config::default().paper_literal());
    assert!(literal.is_paper_literal() && !Config::default().is_paper_literal());
    // each of the four departures is one key of it
    let d = Config::default();
    assert_ne!(literal.bounds, d.bounds);
    assert_ne!(literal.ddp.solver.penalties, d.ddp.solver.penalties);
    assert_ne!(literal.ddp.solver.impact_jacobian, d.ddp.solver.impact_jacobian);
    assert_ne!(literal.evaluation.controller, d.evaluation.controller);
}
