//! The k-d tree finds the nearest model in the documented metric; the controller reproduces the
//! nominal torques on the nominal trajectory.

use controller::{LocalModel, LocalModelController, Metric, Selection};
use nalgebra::{SMatrix, SVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_models(rng: &mut ChaCha8Rng, n: usize) -> Vec<LocalModel<10, 5>> {
    (0..n)
        .map(|k| LocalModel {
            x: SVector::from_fn(|_, _| rng.gen_range(-1.0..1.0)),
            u: SVector::from_fn(|_, _| rng.gen_range(-50.0..50.0)),
            gain: SMatrix::from_fn(|_, _| rng.gen_range(-100.0..100.0)),
            phase: k as f64 * 0.01,
            ..Default::default()
        })
        .collect()
}

#[test]
fn kd_tree_nearest_is_the_nearest_model_in_the_metric() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let w = [1.0, 2.0, 0.5, 1.0, 1.0, 0.1, 0.2, 0.3, 0.1, 0.1];
    for (n, weights) in [(1, [1.0; 10]), (100, [1.0; 10]), (5000, w)] {
        let metric = if weights == [1.0; 10] { Metric::Euclidean } else { Metric::Weighted(weights.to_vec()) };
        let models = random_models(&mut rng, n);
        let c = LocalModelController::with_options(models.clone(), metric, Selection::Nearest).unwrap();
        // the metric as documented: the Euclidean norm after scaling component i by w_i
        let scale = SVector::<f64, 10>::from(weights);
        let distance = |a: &SVector<f64, 10>, b: &SVector<f64, 10>| (a - b).component_mul(&scale).norm();
        for _ in 0..2000 {
            let q: SVector<f64, 10> = SVector::from_fn(|_, _| rng.gen_range(-1.5..1.5));
            let (j, e) = models
                .iter()
                .enumerate()
                .map(|(j, m)| (j, distance(&m.x, &q)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("models");
            let (i, d) = c.nearest(&q);
            let d = d.sqrt();
            assert!(i == j || (d - e).abs() <= 1e-12 * e.max(1.0), "n = {n}: tree {i} ({d}) vs nearest {j} ({e})");
            assert!((d - e).abs() <= 1e-12 * e.max(1.0), "n = {n}: distance {d} vs {e}");
        }
    }
}

#[test]
fn the_within_gait_search_finds_the_first_nearest_model_of_the_gait() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let w = [1.0, 2.0, 0.5, 1.0, 1.0, 0.1, 0.2, 0.3, 0.1, 0.1];
    // gait sizes below, at and across the search's block of 8, and a gait
    // whose models repeat (equally near: the first must be taken)
    let mut gaits: Vec<(f64, Vec<LocalModel<10, 5>>)> =
        [1, 7, 8, 9, 17, 100].iter().map(|n| (0.01, random_models(&mut rng, *n))).collect();
    let twice = random_models(&mut rng, 5);
    gaits.push((0.01, twice.iter().chain(&twice).cloned().collect()));
    let lib =
        controller::LibraryController::new(gaits.clone(), Metric::Weighted(w.to_vec()), Selection::Nearest).unwrap();
    let scale = SVector::<f64, 10>::from(w);
    let mut offset = 0;
    for (g, (_, models)) in gaits.iter().enumerate() {
        for k in 0..300 {
            // random states, and the gait's own model states (distance 0)
            let q: SVector<f64, 10> =
                if k % 3 == 0 { models[k % models.len()].x } else { SVector::from_fn(|_, _| rng.gen_range(-1.5..1.5)) };
            let d: Vec<f64> = models.iter().map(|m| (m.x - q).component_mul(&scale).norm_squared()).collect();
            let least = d.iter().copied().fold(f64::INFINITY, f64::min);
            let first = d.iter().position(|v| *v <= least * (1.0 + 1e-12)).unwrap();
            let i = lib.nearest_in_gait(g, &q) - offset;
            assert!(i < models.len(), "gait {g}: model {i} is outside the gait");
            assert!(d[i] <= least * (1.0 + 1e-12), "gait {g}: model {i} at {} but {least} is the least", d[i]);
            if k % 3 == 0 || g == gaits.len() - 1 {
                assert_eq!(i, first, "gait {g}: equally near models, the first is taken");
            }
        }
        offset += models.len();
    }
}

/// Models along a closed curve, as a gait's are along its orbit: component
/// `j` of model `k` of `n` is `a_j cos(2 pi k / n + b_j)`.
fn orbit_models(rng: &mut ChaCha8Rng, n: usize) -> Vec<LocalModel<10, 5>> {
    let (a, b): (Vec<f64>, Vec<f64>) = (0..10).map(|_| (rng.gen_range(0.2..2.0), rng.gen_range(0.0..6.3))).unzip();
    let mut models = random_models(rng, n);
    for (k, m) in models.iter_mut().enumerate() {
        let phi = std::f64::consts::TAU * k as f64 / n as f64;
        m.x = SVector::from_fn(|j, _| a[j] * (phi + b[j]).cos());
    }
    models
}

#[test]
fn the_candidate_of_the_within_gait_search_changes_only_its_work() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let w = [1.0, 2.0, 0.5, 1.0, 1.0, 0.1, 0.2, 0.3, 0.1, 0.1];
    // orbits of 100 and 13 models, one whose models repeat (equally near
    // models in different blocks: the first is taken), and random models
    let orbit = orbit_models(&mut rng, 100);
    let gaits: Vec<(f64, Vec<LocalModel<10, 5>>)> = vec![
        (0.01, orbit.clone()),
        (0.01, orbit_models(&mut rng, 13)),
        (0.01, orbit.iter().chain(&orbit[..20]).cloned().collect()),
        (0.01, random_models(&mut rng, 40)),
    ];
    let lib =
        controller::LibraryController::new(gaits.clone(), Metric::Weighted(w.to_vec()), Selection::Nearest).unwrap();
    let mut offset = 0;
    for (g, (_, models)) in gaits.iter().enumerate() {
        let n = models.len();
        for k in 0..400 {
            // near the curve at every scale of noise, on a model, and a non-finite state
            let noise = [0.0, 1e-6, 1e-3, 0.05, 0.3, 3.0][k % 6];
            let mut q: SVector<f64, 10> = models[k % n].x + SVector::from_fn(|_, _| rng.gen_range(-1.0..1.0)) * noise;
            if k == 399 {
                q[3] = f64::NAN;
            }
            // the first of the least squared distances of the documented metric
            let d: Vec<f64> = (0..n).map(|i| lib.models().distance2(offset + i, &q)).collect();
            let first = (1..n).fold(0, |b, i| if d[i].total_cmp(&d[b]).is_lt() { i } else { b });
            assert_eq!(lib.nearest_in_gait(g, &q) - offset, first, "gait {g}, query {k}: from the first model");
            for c in [0, k % n, (k * 7 + 3) % n, n - 1, n + 5] {
                let i = lib.nearest_in_gait_from(g, &q, offset + c) - offset;
                assert_eq!(i, first, "gait {g}, query {k} (noise {noise}), candidate {c}: model {i}, not {first}");
            }
        }
        offset += n;
    }
}

#[test]
fn on_the_nominal_states_the_nominal_torques_come_out() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let models = random_models(&mut rng, 300);
    let mut c = LocalModelController::new(models.clone()).unwrap();
    for m in &models {
        let u = c.control_at(&m.x, 0.0);
        assert!((u - m.u).amax() < 1e-12);
    }
    // and a blend of one model is the model
    let mut b =
        LocalModelController::with_options(models.clone(), Metric::Euclidean, Selection::Blend { k: 1 }).unwrap();
    let x = models[7].x + SVector::repeat(1e-3);
    let mut c2 = LocalModelController::new(models.clone()).unwrap();
    assert!((b.control_at(&x, 0.0) - c2.control_at(&x, 0.0)).amax() < 1e-12);
}

#[test]
fn bad_models_are_refused() {
    assert!(LocalModelController::<10, 5>::new(vec![]).is_err());
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut m = random_models(&mut rng, 3);
    m[1].gain[(0, 0)] = f64::NAN;
    assert!(LocalModelController::new(m).unwrap_err().to_string().contains("non-finite"));
}

#[test]
fn a_one_gait_library_is_the_single_gait_controller() {
    use controller::{LibraryController, SampleHold};
    use sim::{Policy, PolicyContext};
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let models = random_models(&mut rng, 60);
    let dt = 0.0066;
    for metric in [Metric::Euclidean, Metric::Weighted(vec![2.0; 10])] {
        let mut single = SampleHold::new(
            LocalModelController::with_options(models.clone(), metric.clone(), Selection::Nearest).unwrap(),
            dt,
        );
        let mut lib = LibraryController::new(vec![(dt, models.clone())], metric, Selection::Nearest).unwrap();
        for k in 0..500 {
            let x: SVector<f64, 10> = SVector::from_fn(|_, _| rng.gen_range(-1.2..1.2));
            let tau = rng.gen_range(0.0..0.7);
            let ctx = PolicyContext { time_since_event: tau, events: k };
            assert_eq!(single.control(0.0, &x, &ctx), lib.control(0.0, &x, &ctx));
            assert_eq!(single.next_sample(tau), lib.next_sample(tau));
        }
    }
}

/// Two random gaits of 30 models, the second far from the first (every state
/// shifted by 10), grid steps 0.01 and 0.007 s, and their library controller.
fn two_gaits(
    rng: &mut ChaCha8Rng,
) -> (Vec<LocalModel<10, 5>>, Vec<LocalModel<10, 5>>, controller::LibraryController<10, 5>) {
    let a = random_models(rng, 30);
    let mut b = random_models(rng, 30);
    for m in &mut b {
        m.x += SVector::repeat(10.0);
    }
    let lib = controller::LibraryController::new(
        vec![(0.01, a.clone()), (0.007, b.clone())],
        Metric::Euclidean,
        Selection::Nearest,
    )
    .unwrap();
    (a, b, lib)
}

#[test]
fn a_library_samples_on_the_grid_of_the_gait_it_chose() {
    use controller::LibraryController;
    use sim::{Policy, PolicyContext};
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let (a, b, mut lib) = two_gaits(&mut rng);
    let ctx = PolicyContext { time_since_event: 0.0305, events: 0 };
    let u = lib.control(0.0, &b[3].x, &ctx);
    assert_eq!(lib.last_gait(), 1);
    assert_eq!(u, b[3].u, "exactly on a model: its nominal torque");
    assert!((lib.next_sample(0.0305).unwrap() - 0.035).abs() < 1e-12);
    let u = lib.control(0.0, &a[5].x, &ctx);
    assert_eq!((lib.last_gait(), u), (0, a[5].u));
    assert!((lib.next_sample(0.0305).unwrap() - 0.04).abs() < 1e-12);
    assert!(LibraryController::<10, 5>::new(vec![], Metric::Euclidean, Selection::Nearest).is_err());
    assert!(LibraryController::new(vec![(0.0, a)], Metric::Euclidean, Selection::Nearest).is_err());
}

#[test]
fn per_step_selection_keeps_the_gait_until_the_next_impact() {
    use controller::LibraryController;
    use sim::{Policy, PolicyContext};
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (a, b, lib) = two_gaits(&mut rng);
    let mut lib = lib.per_step();
    let step0 = PolicyContext { time_since_event: 0.0, events: 0 };
    assert_eq!(lib.control(0.0, &b[0].x, &step0), b[0].u);
    assert_eq!(lib.last_gait(), 1);
    // within the same step a state near gait a still uses gait b's models
    let later = PolicyContext { time_since_event: 0.05, events: 0 };
    let _ = lib.control(0.05, &a[4].x, &later);
    assert_eq!(lib.last_gait(), 1, "no switch within a step");
    // after the impact the gait is chosen again
    let next = PolicyContext { time_since_event: 0.0, events: 1 };
    assert_eq!(lib.control(0.3, &a[0].x, &next), a[0].u);
    assert_eq!(lib.last_gait(), 0);
    // with one gait, per-step selection is the plain nearest model
    let mut one = LibraryController::new(vec![(0.01, a.clone())], Metric::Euclidean, Selection::Nearest).unwrap();
    let mut one_step =
        LibraryController::new(vec![(0.01, a.clone())], Metric::Euclidean, Selection::Nearest).unwrap().per_step();
    for k in 0..200 {
        let x: SVector<f64, 10> = SVector::from_fn(|_, _| rng.gen_range(-1.2..1.2));
        let ctx = PolicyContext { time_since_event: 0.01 * (k % 7) as f64, events: k / 7 };
        assert_eq!(one.control(0.0, &x, &ctx), one_step.control(0.0, &x, &ctx));
    }
}

#[test]
fn gait_interpolation_ends_at_the_gaits_and_is_affine_between() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (a, b) = (random_models(&mut rng, 50), random_models(&mut rng, 50));
    let (da, db) = (0.006, 0.0072);
    for (w, dt_expected) in [(0.0, da), (1.0, db)] {
        let (dt, m) = controller::interpolate_gait((da, &a), (db, &b), w).unwrap();
        let end = if w == 0.0 { &a } else { &b };
        assert_eq!(dt, dt_expected);
        for (k, (mi, ei)) in m.iter().zip(end).enumerate() {
            assert_eq!((mi.x, mi.u, mi.gain), (ei.x, ei.u, ei.gain), "w = {w}, model {k}");
            assert!((mi.phase - k as f64 * dt).abs() < 1e-15);
        }
    }
    let (dt, m) = controller::interpolate_gait((da, &a), (db, &b), 0.25).unwrap();
    assert!((dt - (0.75 * da + 0.25 * db)).abs() < 1e-15);
    for k in [0, 17, 49] {
        let x = 0.75 * a[k].x + 0.25 * b[k].x;
        let gain = 0.75 * a[k].gain + 0.25 * b[k].gain;
        assert!((m[k].x - x).norm() < 1e-12 && (m[k].gain - gain).norm() < 1e-10);
        // the blended model's control is the blend of the two controls only at
        // the blended state's own nominal; check the law, not a tautology
        let q = a[k].x;
        let expect = 0.75 * a[k].u + 0.25 * b[k].u - gain * (q - x);
        assert!((m[k].control(&q) - expect).norm() < 1e-9);
    }
    assert!(controller::interpolate_gait((da, &a), (db, &b[..49]), 0.5).is_err());
    assert!(controller::interpolate_gait((da, &a), (db, &b), 1.5).is_err());
    assert!(controller::interpolate_gait((da, &a), (db, &b), f64::NAN).is_err());
}

#[test]
fn a_switch_margin_keeps_the_last_gait_unless_another_is_nearer_by_the_factor() {
    use sim::{Policy, PolicyContext};
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let (a, b, lib) = two_gaits(&mut rng);
    // 0.6 of the way from gait a's orbit start to gait b's: b's is 1.5 times nearer
    let x = a[0].x + (b[0].x - a[0].x) * 0.6;
    let step0 = PolicyContext { time_since_event: 0.0, events: 0 };
    let step1 = PolicyContext { time_since_event: 0.0, events: 1 };
    let run = |margin: f64| {
        let mut lib = lib.clone().per_step().switch_margin(margin).unwrap();
        let _ = lib.control(0.0, &a[0].x, &step0);
        assert_eq!(lib.last_gait(), 0);
        let _ = lib.control(0.3, &x, &step1);
        lib.last_gait()
    };
    assert_eq!(run(1.0), 1, "without a margin the nearest gait is taken");
    assert_eq!(run(1.4), 1, "b is nearer by more than 1.4");
    assert_eq!(run(1.6), 0, "b is nearer by less than 1.6: keep a");
    assert!(lib.per_step().switch_margin(0.5).is_err());
    assert!(two_gaits(&mut rng).2.switch_margin(f64::NAN).is_err());
}

#[test]
fn the_value_choices_rate_the_deviation_by_each_gaits_value_model() {
    use controller::{GaitChoice, StartValue};
    use sim::{Policy, PolicyContext};
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (a, b, two) = two_gaits(&mut rng);
    // 0.4 of the way from a's orbit start to b's: a's start is nearer
    let x = a[0].x + (b[0].x - a[0].x) * 0.4;
    let dx_a = x - a[0].x;
    let dx_b = x - b[0].x;
    // a's value rises steeply along dx_a, b's gently: the value excess prefers b
    let steep = StartValue { value: 1.0, gradient: SVector::zeros(), hessian: (dx_a * dx_a.transpose()) * 100.0 };
    let gentle = StartValue { value: 5.0, gradient: SVector::zeros(), hessian: SMatrix::identity() };
    assert!((steep.excess(&dx_a) - 50.0 * dx_a.norm_squared().powi(2)).abs() < 1e-9);
    assert!((gentle.cost_to_go(&dx_b) - (5.0 + 0.5 * dx_b.norm_squared())).abs() < 1e-12);
    let choose = |choice: GaitChoice, values: Vec<StartValue<10>>| {
        let mut lib = two.clone().per_step().gait_choice(choice, values).unwrap();
        let _ = lib.control(0.0, &x, &PolicyContext { time_since_event: 0.0, events: 0 });
        lib.last_gait()
    };
    assert_eq!(choose(GaitChoice::NearestStart, vec![]), 0);
    let excess_a = steep.excess(&dx_a);
    let excess_b = gentle.excess(&dx_b);
    assert!(excess_b < excess_a, "{excess_b} < {excess_a}");
    assert_eq!(choose(GaitChoice::ValueMetric, vec![steep, gentle]), 1);
    // the cost-to-go adds the values at the starts: 1 + excess_a against 5 + excess_b
    assert_eq!(choose(GaitChoice::CostToGo, vec![steep, gentle]), usize::from(5.0 + excess_b < 1.0 + excess_a));
    let cheap_b = StartValue { value: 0.0, ..gentle };
    assert_eq!(choose(GaitChoice::CostToGo, vec![steep, cheap_b]), 1);
    // one value model per gait, finite
    let lib =
        controller::LibraryController::new(vec![(0.01, a.clone())], Metric::Euclidean, Selection::Nearest).unwrap();
    assert!(lib.clone().gait_choice(GaitChoice::ValueMetric, vec![]).is_err());
    let nan = StartValue { value: f64::NAN, ..gentle };
    assert!(lib.gait_choice(GaitChoice::CostToGo, vec![nan]).is_err());
}

#[test]
fn the_phase_window_takes_the_nearest_model_of_the_current_phase() {
    // two models whose states lie 0.1 apart but half a period apart in phase
    // (an orbit passing near itself): the state 0.09 along e_0 is nearest to
    // the late model, but 0.02 s after the impact the window of 0.1 s admits
    // only the early one
    let model = |x0: f64, phase: f64, u: f64| LocalModel::<10, 5> {
        x: SVector::from_fn(|i, _| if i == 0 { x0 } else { 0.0 }),
        u: SVector::repeat(u),
        phase,
        ..Default::default()
    };
    let u = SVector::<f64, 5>::repeat;
    let models = vec![model(0.0, 0.0, 1.0), model(0.1, 0.5, 2.0)];
    let x = SVector::<f64, 10>::from_fn(|i, _| if i == 0 { 0.09 } else { 0.0 });
    let window = Selection::PhaseWindow { window: 0.1 };
    let mut phased = LocalModelController::with_options(models.clone(), Metric::Euclidean, window).unwrap();
    let mut nearest = LocalModelController::new(models).unwrap();
    assert_eq!(nearest.control_at(&x, 0.02), u(2.0), "eq. (30) ignores the phase");
    assert_eq!(phased.control_at(&x, 0.02), u(1.0), "the early model is the only one in the window");
    assert_eq!(phased.control_at(&x, 0.45), u(2.0), "the late model is the only one in the window");
    // no model within the window: the nearest of all
    assert_eq!(phased.control_at(&SVector::<f64, 10>::zeros(), 0.25), u(1.0));
    assert_eq!(phased.control_at(&x, 0.25), u(2.0));
}
