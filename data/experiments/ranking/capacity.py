"""Is the ranking head limited by its size and fit, or by what the features show? (scratch)"""
import numpy as np, torch as th, time
from mavca import ranking
from mavca.evaluation import load_policy
from mavca.imitation import Actor
th.set_num_threads(1)
c = lambda x: x - x.mean(1, keepdims=True)
def load(p):
    z = np.load(p); return z['feature'], z['action'], ranking.advantages(z['scores'], 6.0)
f1, _, a1 = load('runs/ranking/plain.npz'); f2, _, a2 = load('runs/ranking/rand.npz')
F, A = np.concatenate([f1, f2]), np.concatenate([a1, a2])
vf, vl, va = load('runs/ranking/val.npz')
actor = Actor(load_policy('data/models/cpu/seeds/seed_2/policy.zip').policy.actor).eval()
for hidden, epochs in (((512, 512, 512), 60),):
    t0 = time.time()
    head = ranking.RankingHead(F.shape[1], hidden)
    losses = ranking.fit_head(head, F, A, epochs=epochs)
    head.eval()
    with th.no_grad():
        pv, pt = head(th.as_tensor(vf)).numpy(), head(th.as_tensor(F[:20000])).numpy()
    r2 = lambda p, a: 1 - ((c(p) - c(a)) ** 2).mean() / (c(a) ** 2).mean()
    print(hidden, epochs, f"train loss {losses[-1]:.3f} centered R2 train {r2(pt, A[:20000]):.3f} val {r2(pv, va):.3f}",
          ranking.gradient_cosine(head, actor, vf, vl), f"{time.time()-t0:.0f} s", flush=True)
