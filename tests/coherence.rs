//! The improved algorithm's claim (thesis §6.4, Figs 15 and 18): at α = 1 the swarm
//! "remained coherent as one group throughout with no subdivisions observed at any time".
//! Checked on the real binaries, one process per robot in lockstep, on the first seeds
//! (not chosen), every tick of 1,000.

use crate::common::*;

#[test]
fn at_alpha_one_twenty_robots_stay_one_swarm_for_a_thousand_ticks_on_several_seeds() {
    let dir = scratch("coherence");
    for seed in 1..=4u64 {
        let out = dir.join(format!("seed-{seed}"));
        let seed_text = seed.to_string();
        let o = run(&[
            "run",
            "--robots",
            "20",
            "--alpha",
            "1",
            "--steps",
            "1000",
            "--seed",
            &seed_text,
            "--timing",
            "lockstep",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "seed {seed}");
        assert_eq!(summary(&out)["deadline_misses"], 0, "seed {seed}");
        assert_one_row_per_tick(&out, 1001);
        for r in csv_rows(&out.join("metrics.csv")) {
            let (tick, alive, subswarms) = (&r[0], &r[1], &r[3]);
            assert_eq!(alive, "20", "seed {seed} tick {tick}: a robot died");
            assert_eq!(subswarms, "1", "seed {seed} tick {tick}: the swarm split");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
