"""How much of the expert's ranking does each observation explain? (scratch)
Scored DAgger steps flown by the shipped seed 2 actor on plain corridors, with the true 9x16 grid
kept beside the encoder's features; one head per input, same sizes, on the same steps."""
import numpy as np, torch as th, time, tempfile
from pathlib import Path
from mavca import ranking
from mavca.evaluation import load_policy
from mavca.imitation import Actor, collect_kwargs, collect_parallel
from mavca.policy import policy_encoder, save_depth_encoder
from mavca.profiles import load_profile
th.set_num_threads(1)
out = Path('runs/ranking/truegrid.npz')
prof = load_profile('cpu'); ws = prof.warm_start
model = load_policy('data/models/cpu/seeds/seed_2/policy.zip')
actor = Actor(model.policy.actor).eval()
if not out.exists():
    with tempfile.TemporaryDirectory() as tmp:
        ap, ep = Path(tmp) / 'a.pt', Path(tmp) / 'e.pt'
        th.save(actor, ap); save_depth_encoder(policy_encoder(model), ep)
        d = collect_parallel(30000, 2, 41, actor_path=str(ap), encoder_path=str(ep), beta=ws.beta,
                             scores=True, keep_frames=True, **collect_kwargs(prof))
    np.savez(out, feature=d['feature'], target=d['target'], state=d['state'], action=d['action'], scores=d['scores'])
z = np.load(out)
adv = ranking.advantages(z['scores'], 6.0)
c = lambda x: x - x.mean(1, keepdims=True)
n = len(adv); cut = int(n * 0.85)  # episodes are contiguous per worker; the last 15 % of worker 1's held out
inputs = {'encoder features': z['feature'],
          'true grid + state': np.concatenate([z['target'].reshape(n, -1), z['state']], 1),
          'state only': z['state'].astype(np.float32)}
for name, x in inputs.items():
    head = ranking.RankingHead(x.shape[1]); ranking.fit_head(head, x[:cut], adv[:cut]); head.eval()
    with th.no_grad(): p = head(th.as_tensor(x, dtype=th.float32)).numpy()
    r2 = lambda s: 1 - ((c(p[s]) - c(adv[s])) ** 2).mean() / (c(adv[s]) ** 2).mean()
    print(f"{name}: centered R2 train {r2(slice(0, cut)):.3f} val {r2(slice(cut, n)):.3f}", flush=True)
    if name == 'encoder features':
        print('  cosine', ranking.gradient_cosine(head, actor, x[cut:], z['action'][cut:]), flush=True)
