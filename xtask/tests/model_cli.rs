//! `cargo xtask model` prints exactly what the library computes and refuses bad vectors.

use std::process::Command;

fn xtask(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_xtask")).args(args).output().expect("run xtask")
}

#[test]
fn model_prints_the_library_values() {
    let out =
        xtask(&["model", "--q", "-0.2,0.5,-0.1,0.4,-0.8", "--qdot", "-0.9,0.6,0.3,1.1,-1.4", "--u", "10,-20,15,5,-3"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let robot = biped5::Biped::default();
    let q = [-0.2, 0.5, -0.1, 0.4, -0.8];
    let m = robot.mass_matrix(&q);
    for i in 0..5 {
        for j in 0..5 {
            assert_eq!(v["M"][i][j].as_f64().unwrap(), m[(i, j)]);
        }
    }
    let x = nalgebra::SVector::<f64, 10>::from([-0.2, 0.5, -0.1, 0.4, -0.8, -0.9, 0.6, 0.3, 1.1, -1.4]);
    let u = nalgebra::SVector::<f64, 5>::from([10.0, -20.0, 15.0, 5.0, -3.0]);
    let qdd = robot.forward_dynamics(&x, &u);
    for i in 0..5 {
        assert_eq!(v["qddot"][i].as_f64().unwrap(), qdd[i]);
    }
    assert_eq!(v["hip"]["pos"][1].as_f64().unwrap(), robot.kinematics(&x).hip.pos[1]);
    assert!(v.get("impact").is_none(), "the swing foot is off the ground");
    let out = xtask(&["model", "--q", "-0.2,0.5,-0.1,0.4,-0.8", "--qdot", "-0.9,0.6,0.3,1.1,-1.4", "--impact"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["impact"]["x_plus"].as_array().unwrap().len(), 10);
    assert_eq!(v["impact"]["impulse"].as_array().unwrap().len(), 2);
}

#[test]
fn malformed_vectors_exit_2_with_a_clear_message() {
    for (args, needle) in [
        (vec!["model", "--q", "1,2", "--qdot", "0,0,0,0,0"], "--q needs 5"),
        (vec!["model", "--q", "1,2,x,4,5", "--qdot", "0,0,0,0,0"], "'x'"),
        (vec!["model", "--q", "0,0,0,0,0", "--qdot", "0,0,nan,0,0"], "not finite"),
        (vec!["model", "--q", "0,0,0,0,0", "--qdot", "0,0,0,0,0", "--slope", "95"], "--slope"),
    ] {
        let out = xtask(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}
