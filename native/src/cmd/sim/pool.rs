//! Expert runs on worker threads, delivered in job order to the (rendering) main thread.
//!
//! Physics is cheap next to rendering, but overlapping the two still pays: while the main thread
//! renders and writes episode `j`, workers are already simulating `j+1, j+2, ...`.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::Scope;

use regen_core::suites::{ExpertRun, InitState, Task};

/// One expert run to perform.
#[derive(Clone, Debug)]
pub struct Job {
    /// The task.
    pub task: Task,
    /// Its init state.
    pub init: InitState,
    /// Step budget.
    pub max_steps: u32,
    /// Noise scale.
    pub noise: f32,
    /// Expert seed.
    pub seed: u64,
    /// Perturbation of the executed actions (DART).
    pub perturb: regen_core::suites::Perturbation,
    /// Where the expert takes over (DAgger relabelling); `None`: the init state.
    pub start: Option<regen_core::sim::SimState>,
}

impl Job {
    fn run(&self) -> ExpertRun {
        if let Some(start) = &self.start {
            return regen_core::suites::run_expert_from(
                &self.task,
                self.init,
                start,
                self.max_steps,
                self.noise,
                self.seed,
            );
        }
        regen_core::suites::run_expert_perturbed(
            &self.task,
            self.init,
            self.max_steps,
            self.noise,
            self.seed,
            self.perturb,
        )
    }
}

/// Receives finished runs and hands them out in job order.
pub struct OrderedRuns<'a> {
    rx: Option<Receiver<(usize, ExpertRun)>>,
    pending: HashMap<usize, ExpertRun>,
    stop: &'a AtomicBool,
}

/// Shared state of the workers (lives outside the scope so workers can borrow it).
pub struct Pool<'j> {
    jobs: &'j [Job],
    next: AtomicUsize,
    stop: AtomicBool,
}

impl<'j> Pool<'j> {
    /// A pool over `jobs`.
    pub fn new(jobs: &'j [Job]) -> Pool<'j> {
        Pool { jobs, next: AtomicUsize::new(0), stop: AtomicBool::new(false) }
    }

    /// Starts `threads` workers in `scope` (at least one when there is a job).
    pub fn start<'s>(&'s self, scope: &'s Scope<'s, '_>, threads: usize) -> OrderedRuns<'s> {
        let threads = threads.clamp(1, self.jobs.len().max(1));
        let (tx, rx) = sync_channel(2 * threads);
        if !self.jobs.is_empty() {
            for _ in 0..threads {
                let tx: SyncSender<(usize, ExpertRun)> = tx.clone();
                scope.spawn(move || self.work(tx));
            }
        }
        OrderedRuns { rx: Some(rx), pending: HashMap::new(), stop: &self.stop }
    }

    fn work(&self, tx: SyncSender<(usize, ExpertRun)>) {
        while !self.stop.load(Ordering::Relaxed) {
            let j = self.next.fetch_add(1, Ordering::Relaxed);
            let Some(job) = self.jobs.get(j) else { break };
            if tx.send((j, job.run())).is_err() {
                break;
            }
        }
    }
}

impl OrderedRuns<'_> {
    /// The run of job `j` (blocking until a worker delivers it); `None` if the workers are gone.
    pub fn get(&mut self, j: usize) -> Option<ExpertRun> {
        loop {
            if let Some(run) = self.pending.remove(&j) {
                return Some(run);
            }
            let (k, run) = self.rx.as_ref()?.recv().ok()?;
            self.pending.insert(k, run);
        }
    }
}

impl Drop for OrderedRuns<'_> {
    /// Stops the workers: no new jobs are taken and blocked senders fail.
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.rx.take();
    }
}
