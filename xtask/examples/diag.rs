use controller::LocalModelController;
use nalgebra::SVector;
use sim::{Policy, PolicyContext, SimSettings, Simulator};
use xtask::{artifact, pipeline};

struct Logged {
    c: LocalModelController<10, 5>,
    log: Vec<(f64, usize, f64)>,
}
impl Policy<10, 5> for Logged {
    fn control(&mut self, t: f64, x: &SVector<f64, 10>, ctx: &PolicyContext) -> SVector<f64, 5> {
        let u = self.c.control_at(x, ctx.time_since_event);
        let d = (x - self.c.models()[self.c.last_model].x).norm();
        self.log.push((t, self.c.last_model, d));
        u
    }
}

fn main() {
    let path = std::env::args().nth(1).unwrap_or("results/gait.json".into());
    let g = artifact::read_gait(std::path::Path::new(&path)).unwrap();
    let cfg = xtask::config::Config::default();
    let robot = pipeline::robot(&cfg, g.speed, 0.0).unwrap();
    let inner = Logged { c: LocalModelController::new(pipeline::controller_models(&g)).unwrap(), log: vec![] };
    let mut p = controller::SampleHold::new(inner, g.ddp.dt);
    let sim = Simulator::new(&robot, SimSettings::default()).unwrap();
    let x0 = SVector::from(g.ddp.states[0]);
    let run = sim.run(&mut p, &x0, 5.0, &[]);
    println!("{:?} events {}", run.outcome, run.events.len());
    for (i, (t, k, d)) in p.inner.log.iter().enumerate() {
        if i % 3 == 0 {
            println!("t {t:.3} model {k} (expected {:.0}) dist {d:.4}", (t % g.period) / g.ddp.dt);
        }
    }
}
