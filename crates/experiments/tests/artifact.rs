//! The atomic writer: a reader sees the old file or the new one, a failed
//! write leaves the old content and no temporary file, a writer killed
//! mid-write leaves the old file or the new one (never a part), and its
//! debris is removed by the next write.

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
fn a_temporary_file_left_by_a_killed_writer_is_removed_by_the_next_write() {
    let d = tempfile::tempdir().expect("temporary directory");
    let p = d.path().join("gait.json");
    // the debris of an earlier writer, whose process is gone
    let mut gone = std::process::Command::new("true").spawn().expect("a child process");
    gone.wait().expect("the child ends");
    let debris = d.path().join(format!(".gait.json.tmp-{}-0", gone.id()));
    std::fs::write(&debris, b"a partial write of an earlier run, longer than the new content").expect("write");
    write_atomic(&p, b"complete").expect("a write over the debris succeeds");
    assert_eq!(std::fs::read(&p).expect("read"), b"complete");
    assert_eq!(entries(d.path()), vec!["gait.json"], "the debris is gone");
}

/// Set in the child process of the kill test: the path it writes to.
const WRITER: &str = "EXPERIMENTS_ARTIFACT_TEST_WRITER";

fn version(i: u8) -> Vec<u8> {
    vec![b'a' + i; 8 << 20]
}

#[test]
fn a_writer_killed_mid_write_leaves_the_old_file_or_the_new_one_whole() {
    if let Some(path) = std::env::var_os(WRITER) {
        // the child: rewrite the file with alternating versions until killed
        for i in 0.. {
            write_atomic(std::path::Path::new(&path), &version(i % 2)).expect("write");
        }
    }
    let d = tempfile::tempdir().expect("temporary directory");
    let p = d.path().join("library.json");
    let (old, new) = (version(0), version(1));
    for round in 0..6u64 {
        write_atomic(&p, &old).expect("first version");
        let mut child = std::process::Command::new(std::env::current_exe().expect("test binary"))
            .args(["--exact", "a_writer_killed_mid_write_leaves_the_old_file_or_the_new_one_whole", "--test-threads=1"])
            .env(WRITER, &p)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("spawn the writer");
        std::thread::sleep(std::time::Duration::from_millis(40 + 23 * round));
        child.kill().expect("kill the writer");
        child.wait().expect("reap the writer");
        let seen = std::fs::read(&p).expect("the target exists");
        assert!(seen == old || seen == new, "round {round}: a torn file of {} bytes", seen.len());
    }
}
