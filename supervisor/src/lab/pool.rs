//! Running a batch of independent runs a few at a time (sweeps and studies).

use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Runs `run(&job(i))` for every `i` in `0..n`, `workers` at a time, until `stop` is set,
/// and calls `done(k, job, &result)` after each, `k` counting the finished ones. A job is
/// built by `job(i)` only when its turn comes, so a long batch costs no memory before it
/// runs. The results come in job order; a job not started because of `stop` has none.
pub fn run_all<J, R: Send>(
    n: usize,
    workers: usize,
    stop: &AtomicBool,
    job: impl Fn(usize) -> J + Sync,
    run: impl Fn(&J) -> R + Sync,
    done: impl Fn(usize, &J, &R) + Sync,
) -> anyhow::Result<Vec<Option<R>>> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(workers.max(1))
        .build()?;
    let finished = AtomicUsize::new(0);
    Ok(pool.install(|| {
        (0..n)
            .into_par_iter()
            // One run per task: runs are long and uneven.
            .with_max_len(1)
            .map(|i| {
                if stop.load(Ordering::Relaxed) {
                    return None;
                }
                let job = job(i);
                let job = &job;
                let r = run(job);
                done(finished.fetch_add(1, Ordering::Relaxed) + 1, job, &r);
                Some(r)
            })
            .collect()
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_job_runs_once_results_keep_job_order_and_stop_skips_the_rest() {
        let jobs: Vec<u32> = (0..40).collect();
        let stop = AtomicBool::new(false);
        let counted = AtomicUsize::new(0);
        let r = run_all(
            jobs.len(),
            3,
            &stop,
            |i| jobs[i],
            |j| j * 2,
            |k, _, _| {
                counted.fetch_max(k, Ordering::Relaxed);
            },
        )
        .unwrap();
        assert_eq!(r, jobs.iter().map(|j| Some(j * 2)).collect::<Vec<_>>());
        assert_eq!(counted.load(Ordering::Relaxed), 40);
        let r = run_all(
            jobs.len(),
            1,
            &stop,
            |i| jobs[i],
            |&j| {
                if j == 4 {
                    stop.store(true, Ordering::Relaxed);
                }
                j
            },
            |_, _, _| {},
        )
        .unwrap();
        assert_eq!(
            r.iter().flatten().count(),
            5,
            "one worker: jobs 0-4, then stop"
        );
        assert!(r[5..].iter().all(Option::is_none));
    }
}
