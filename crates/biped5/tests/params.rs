//! Bad parameter input is refused with an error naming the field.

use biped5::{Biped, BipedParams, ContactParams, CostWeights, Error, WalkingTask};

#[test]
fn default_is_table_1_and_round_trips_through_toml() {
    let p = BipedParams::default();
    assert_eq!(p.calf.mass, 6.90);
    assert_eq!(p.torso.com, 0.29);
    assert!((p.total_mass() - 75.16).abs() < 1e-12);
    let text = toml::to_string(&p).unwrap();
    let back: BipedParams = toml::from_str(&text).unwrap();
    assert_eq!(back, p);
    assert_eq!(CostWeights::default().torque, [1e-2, 1e-3, 1e-3, 1e-3, 1e-3]);
}

#[test]
fn unknown_key_is_named() {
    let err =
        toml::from_str::<BipedParams>("[calf]\nmass = 6.9\ninertia = 0.15\nlength = 0.38\ncom = 0.24\nmas = 3.0\n")
            .unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("mas"), "{msg}");
    assert!(msg.contains("unknown field"), "{msg}");
}

#[test]
fn negative_mass_and_nan_are_refused_with_the_field_name() {
    let mut p = BipedParams::default();
    p.thigh.mass = -1.0;
    let e = Biped::new(p, ContactParams::default(), 0.0).unwrap_err();
    assert!(matches!(e, Error::InvalidParameter { name: "thigh.mass", .. }), "{e}");
    assert!(e.to_string().contains("thigh.mass"));

    let p: BipedParams = toml::from_str("gravity = nan").unwrap();
    let e = p.validate().unwrap_err();
    assert!(e.to_string().contains("gravity"), "{e}");

    let mut p = BipedParams::default();
    p.calf.com = 0.5; // beyond the calf's 0.38 m
    assert!(p.validate().unwrap_err().to_string().contains("calf.com"));

    let c = CostWeights { discount: 0.0, ..Default::default() };
    assert!(c.validate().unwrap_err().to_string().contains("discount"));
    let e = WalkingTask::new(c).unwrap_err();
    assert!(matches!(e, Error::InvalidParameter { name: "discount", .. }), "{e}");
    assert!(WalkingTask::default().with_speed(9.0).unwrap_err().to_string().contains("desired_speed"));
    assert!(Biped::default().with_slope(f64::NAN).unwrap_err().to_string().contains("slope"));
}
