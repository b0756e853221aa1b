import lasesom, matplotlib.pyplot as plt

model = lasesom.load_model("models/marker-ae")        # the shipped marker AE (bundled bar set)
bar = lasesom.load_dataset("datasets/bar")
start, target = bar.shapes[0], bar.shapes[4000]       # (8, 3) markers in metres
print(model.kind, model.encode(start))                # its 4-d latent code
plan = model.plan(start, target, steps=20)            # geodesic in the learned shape space
print(plan.lengths)                                   # metres: linear, shortest-path, geodesic, ...
ax = plt.figure().add_subplot(projection="3d")
for i, s in enumerate(plan.shapes):                   # (21, 8, 3), world frame
    ax.plot(*s.T, color=plt.cm.viridis(i / 20))
ax.plot(*target.T, "k--", label="target")
ax.legend()
plt.savefig("plan.png")
