"""Gate round 6 (issue 14, the audio content floor): the baseline's prior share times its class
coverage, scored offline on collect_v4.py data (``... sim SEED 10 UR5 BAXTER DIR content``).

Usage: python score_v6.py SEEDS SIM_DIR [OUT.md]
Per variant and content pair: gain over the target-only baseline averaged over counts 4..10 for
each seed, their mean and range, and the worst (seed-mean) count; then the audio floor (>= +4 on
the four audio content pairs). The rule was fixed before any of these runs (gate.py docstring);
seed 0 is the design seed of round 4 and is shown apart from the reported seeds."""
import sys

import numpy as np
from score_v4 import curve, fixed, gate, load

from ikt_ros.gating.gate import class_coverage

VARIANTS = {
    "KEMA alone": fixed(0.0, "linear"),
    "round 4 (prior 1:1 whatever the coverage)": gate({"coverage_prior": 0.0}),
    "round 6 (shipped: baseline share 0.5 x coverage)": gate(),
}


def _unnormalised(u):
    """The other form considered: the baseline's unnormalised prior weight times coverage."""
    cov = class_coverage(u["ev"])
    return gate({"coverage_prior": 0.0, "prior_baseline": cov})(u)


VARIANTS["variant: prior weights coverage : 1 (not chosen)"] = _unnormalised
AUDIO = ["content_shake-audio_shake-audio", "content_drop-audio_drop-audio",
         "content_lower-audio_lower-audio", "content_pick-audio_pick-audio"]


def main() -> None:
    seeds = [int(s) for s in sys.argv[1].split(",")]
    sim_dir = sys.argv[2]
    data = {s: load(f"{sim_dir}/seed{s}_*.json") for s in seeds}
    pairs = sorted({k for d in data.values() for k in d})
    lines = [f"Fold seeds {sys.argv[1]}; gain over the baseline, points, mean over counts 4..10 "
             "(per seed), and the worst count of the seed-mean curve.", "",
             "| variant | pair | per seed | mean | worst count | gain at 4 / 5 / 6 objects |",
             "|---|---|---|---|---|---|"]
    for name, fn in VARIANTS.items():
        audio = []
        for pair in pairs:
            gains = []
            for s in seeds:
                _, base = curve(data[s][pair], fixed(1.0, "linear"))
                _, acc = curve(data[s][pair], fn)
                gains.append(acc - base)
            g = np.mean(gains, axis=0)
            per_seed = ", ".join(f"{x.mean():+.1f}" for x in gains)
            lines.append(f"| {name} | {pair.split('_', 1)[1]} | {per_seed} | "
                         f"**{g.mean():+.2f}** | {g.min():+.1f} | "
                         f"{' / '.join(f'{x:+.1f}' for x in g[:3])} |")
            if pair in AUDIO:
                audio.append(g.mean())
        lines.append(f"| {name} | audio pairs >= +4 | | **{sum(a >= 4 for a in audio)} of "
                     f"{len(audio)}** | | |")
    text = "\n".join(lines) + "\n"
    print(text)
    if len(sys.argv) > 3:
        with open(sys.argv[3], "w") as fh:
            fh.write(text)


if __name__ == "__main__":
    main()
