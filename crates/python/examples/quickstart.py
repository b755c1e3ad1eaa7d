"""Optimise the gait, look at DDP's local models, push the walker, plot.

    pip install ./crates/python[plot]
    python crates/python/examples/quickstart.py   # writes quickstart.png

The same steps as ``cargo xtask optimize`` and ``cargo xtask evaluate push``.
"""

import numpy as np

import hybrid_ocp as ho

# Stage 1 (collocation, multi-start) and stage 2 (discounted DDP through the impact)
gait = ho.optimize_gait(speed=0.5)
print(gait)
print(f"period {gait.period:.4f} s, step {gait.step_length:.4f} m, V(x0) = {gait.value:.6f}")

# DDP's local models: u = u_bar - K (x - x_bar) at each of the N grid points
K = gait.gains
print(f"{K.shape[0]} local models; largest gain norm {np.linalg.norm(K, axis=(1, 2)).max():.1f}")

# The model itself, on a batch of states along the gait
model = ho.BipedModel()
xdot = model.flow(gait.states[:-1], gait.controls)
print(f"swing-foot height along the step: min {model.guard(gait.states).min():.4f} m")

# The paper's push: 30 N s forward at t = 3 s, under the default controller
calm = ho.simulate(gait, horizon=6.0)
pushed = ho.simulate(gait, horizon=6.0, pushes=[(30.0, 3.0, 0.1)])
print(f"after the push: survived {pushed['survived']}, torque cost {pushed['torque_cost']:.0f} "
      f"against {calm['torque_cost']:.0f} without it")

# The experiments return the dicts of the CLI's evaluate-*.json
push = ho.evaluate("push", gait, horizon=6.0)
print("push experiment:", {c["controller"]: c["survived"] for c in push["cases"]} if "cases" in push else list(push))

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    raise SystemExit("matplotlib is not installed: pip install ./crates/python[plot] for the figure")

fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
for run, label in [(calm, "no push"), (pushed, "30 N s at 3 s")]:
    ax[0].plot(run["t"], run["x"][:, 0], label=label)
    ax[1].plot(run["t"][: len(run["u"])], run["u"][:, 1], label=label)
for t in pushed["impact_times"]:
    ax[0].axvline(t, color="0.85", lw=0.5)
ax[0].set_ylabel("q1 [rad]")
ax[1].set_ylabel("u2 [N m]")
ax[1].set_xlabel("t [s]")
ax[0].legend()
fig.tight_layout()
fig.savefig("quickstart.png", dpi=120)
print("wrote quickstart.png")
