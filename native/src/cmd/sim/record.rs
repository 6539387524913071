//! The main thread's part of `sim demos`: render successful runs into episodes, and hand the
//! files to a writer thread (MCAP encoding and I/O overlap the next episode's rendering). Files
//! are written in the order they are queued, so a `summary.json` queued after a task's episodes
//! never lands before them.

use std::path::PathBuf;
use std::sync::mpsc::{SyncSender, sync_channel};
use std::thread::{Scope, ScopedJoinHandle};
use std::time::Instant;

use anyhow::Context;
use regen_core::data::{Episode, StatsAccumulator, write_episode};
use regen_core::render::Renderer;
use regen_core::suites::{ExpertRun, Task};

use crate::files::{AtomicFile, write_atomic};

/// Seconds spent in each part of the pipeline.
#[derive(Debug, Default)]
pub struct Times {
    /// Main thread waiting for the physics workers.
    pub wait: f64,
    /// Main thread rendering (including the renderer's start).
    pub render: f64,
    /// Writer thread encoding and writing files.
    pub write: f64,
}

/// A file for the writer thread.
enum WriteJob {
    /// An episode, encoded as MCAP.
    Episode(Box<Episode>, PathBuf),
    /// Raw bytes (JSON summaries).
    Bytes(Vec<u8>, PathBuf),
}

impl WriteJob {
    fn write(self) -> anyhow::Result<()> {
        match self {
            WriteJob::Episode(ep, path) => {
                let mut file = AtomicFile::create(&path)?;
                write_episode(file.writer(), &ep).with_context(|| format!("writing {}", path.display()))?;
                file.commit()
            }
            WriteJob::Bytes(bytes, path) => write_atomic(&path, &bytes),
        }
    }
}

/// Renders runs, accumulates normalisation stats, and queues files for the writer thread.
pub struct Recorder<'s> {
    res: u32,
    renderer: Option<Renderer>,
    stats: StatsAccumulator,
    /// Time spent so far (`write` is filled in by [`Recorder::finish`]).
    pub times: Times,
    tx: Option<SyncSender<WriteJob>>,
    writer: Option<ScopedJoinHandle<'s, anyhow::Result<f64>>>,
}

impl<'s> Recorder<'s> {
    /// A recorder of `res`-pixel episodes whose writer thread runs in `scope`. `stats` already
    /// holds the resumed episodes. The renderer starts on the first episode to render.
    pub fn start(scope: &'s Scope<'s, '_>, res: u32, stats: StatsAccumulator) -> Recorder<'s> {
        let (tx, rx) = sync_channel::<WriteJob>(2);
        let writer = scope.spawn(move || {
            let mut busy = 0.0;
            for job in rx {
                let t0 = Instant::now();
                job.write()?;
                busy += t0.elapsed().as_secs_f64();
            }
            Ok(busy)
        });
        Recorder { res, renderer: None, stats, times: Times::default(), tx: Some(tx), writer: Some(writer) }
    }

    /// Renders `run` into an episode, adds it to the stats and queues it for `path`.
    pub fn record(&mut self, run: ExpertRun, task: &Task, path: PathBuf) -> anyhow::Result<()> {
        let t0 = Instant::now();
        if self.renderer.is_none() {
            let r = pollster::block_on(Renderer::new(self.res)).context("cannot start the renderer")?;
            self.renderer = Some(r);
        }
        let r = self.renderer.as_mut().context("renderer missing")?;
        let init = run.init.index;
        let ep = pollster::block_on(run.into_episode(task, r))
            .with_context(|| format!("rendering task {} episode {init}", task.id))?;
        self.times.render += t0.elapsed().as_secs_f64();
        self.stats.push_episode(&ep);
        self.send(WriteJob::Episode(Box::new(ep), path))
    }

    /// Queues `bytes` to be written atomically to `path` (after everything queued before).
    pub fn write_file(&mut self, path: PathBuf, bytes: Vec<u8>) -> anyhow::Result<()> {
        self.send(WriteJob::Bytes(bytes, path))
    }

    fn send(&mut self, job: WriteJob) -> anyhow::Result<()> {
        let sent = self.tx.as_ref().is_some_and(|tx| tx.send(job).is_ok());
        if sent {
            return Ok(());
        }
        // The writer stopped: it failed; report its error.
        self.join().and_then(|_| anyhow::bail!("the file writer stopped"))
    }

    fn join(&mut self) -> anyhow::Result<f64> {
        self.tx.take();
        let writer = self.writer.take().context("the file writer already stopped")?;
        writer.join().map_err(|_| anyhow::anyhow!("the file writer panicked"))?
    }

    /// Waits until every queued file is written; returns the stats and the timings.
    pub fn finish(mut self) -> anyhow::Result<(StatsAccumulator, Times)> {
        self.times.write = self.join()?;
        Ok((std::mem::take(&mut self.stats), std::mem::take(&mut self.times)))
    }
}
