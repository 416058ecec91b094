"""Candidate Q's choice on P's runs (docs/results.md): each finalist validated again on the 20
validation courses at cap 1000; the best mean chosen (of equal means the earlier episode); its
protocol evaluation (P's figure where it is P's chosen finalist). Writes q/choice.json as it goes
(a rerun skips what is there). Usage: python3 qchoice.py SEED..."""
import json, os, subprocess, sys, time, glob
ROOT = "/work/main"
FIN = f"{ROOT}/docs/results/cnn-hour-p-choice/finalists"
OUT = f"{ROOT}/runs/q/choice.json"
BIN = f"{ROOT}/target/release/flapai"
env = dict(os.environ, FLAPAI_SIMD="avx2")
done = json.load(open(OUT)) if os.path.exists(OUT) else {}
def ev(ckpt, first, n, cap):
    t = time.time()
    out = subprocess.run(["nice", "-n", "19", BIN, "eval", ckpt, "--first-course", str(first), "--episodes", str(n),
                          "--max-score", str(cap), "--json"], env=env, capture_output=True, text=True, check=True).stdout
    r = json.loads(out); r.pop("scores", None); r["seconds"] = time.time() - t
    return r
p_report = json.load(open(f"{ROOT}/docs/results/cnn-hour-p-choice/report.json"))
for seed in sys.argv[1:]:
    d = done.setdefault(seed, {"finalists": {}})
    for ck in sorted(glob.glob(f"{FIN}/seed-{seed}/checkpoints/finalists/*.ckpt")):
        ep = str(int(ck.split("-")[-1].split(".")[0]))
        if ep not in d["finalists"]:
            d["finalists"][ep] = ev(ck, 2000000000, 20, 1000)
            json.dump(done, open(OUT, "w"), indent=1)
            print(seed, ep, d["finalists"][ep]["mean"], round(d["finalists"][ep]["seconds"], 1), flush=True)
    best = sorted(d["finalists"].items(), key=lambda kv: (-kv[1]["mean"], int(kv[0])))[0][0]
    d["chosen"] = int(best)
    p = next(x for x in p_report["results"] if str(x["seed"]) == seed)
    if p.get("episode") == int(best):
        d["protocol"] = {"mean": p["protocol"]["mean"], "seconds": p["protocol_seconds"], "from": "P's chosen"}
    elif "protocol" not in d:
        ck = glob.glob(f"{FIN}/seed-{seed}/checkpoints/finalists/episode-{int(best):08d}.ckpt")[0]
        d["protocol"] = ev(ck, 1000000000, 100, 10000)
    json.dump(done, open(OUT, "w"), indent=1)
    print(seed, "chosen", best, "protocol", d["protocol"]["mean"], flush=True)
