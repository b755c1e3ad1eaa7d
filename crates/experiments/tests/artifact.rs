//! The atomic writer: a reader sees the old file or the new one, a failed
//! write leaves the old content and no temporary file, and the debris of an
//! interrupted writer does not disturb the target.

use experiments::artifact::write_atomic;

fn entries(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).expect("dir").map(|e| e.expect("entry").file_name().to_string_lossy().into()).collect();
    v.sort();
    v
}

#[test]
fn a_write_replaces_the_file_whole_and_leaves_no_temporary() {
    let d = tempfile::tempdir().expect("temporary directory");
    let p = d.path().join("a.json");
    write_atomic(&p, b"old").expect("first write");
    write_atomic(&p, b"new content").expect("second write");
    assert_eq!(std::fs::read(&p).expect("read"), b"new content");
    assert_eq!(entries(d.path()), vec!["a.json"]);
    // into a directory that does not exist yet
    let q = d.path().join("sub/dir/b.json");
    write_atomic(&q, b"x").expect("nested write");
    assert_eq!(std::fs::read(&q).expect("read"), b"x");
}

#[test]
fn a_failed_write_keeps_the_old_target_and_cleans_up() {
    let d = tempfile::tempdir().expect("temporary directory");
    // the target is a non-empty directory: the rename must fail
    let target = d.path().join("results.json");
    std::fs::create_dir(&target).expect("mkdir");
    std::fs::write(target.join("keep"), b"kept").expect("write");
    let err = write_atomic(&target, b"new").expect_err("cannot replace a directory");
    assert!(format!("{err:#}").contains("renaming"), "{err:#}");
    assert_eq!(std::fs::read(target.join("keep")).expect("read"), b"kept");
    assert_eq!(entries(d.path()), vec!["results.json"], "no temporary file left");
}

#[test]
fn debris_of_an_interrupted_writer_does_not_disturb_the_target() {
    let d = tempfile::tempdir().expect("temporary directory");
    let p = d.path().join("gait.json");
    write_atomic(&p, b"complete").expect("write");
    // a writer killed before its rename leaves only its temporary file
    std::fs::write(d.path().join(".gait.json.tmp-999999"), b"parti").expect("write");
    assert_eq!(std::fs::read(&p).expect("read"), b"complete");
    write_atomic(&p, b"complete again").expect("a new write succeeds");
    assert_eq!(std::fs::read(&p).expect("read"), b"complete again");
}
