//! The run's outputs: `results.json`, `results.md` and the SVG plots, from the stage records.

use std::path::Path;

use regen_core::continual::Strategy;
use regen_core::eval::metrics::{ClMetrics, SuccessMatrix};
use serde::{Deserialize, Serialize};

use super::protocol::Protocol;
use super::stage::StageRecord;
use crate::model_io::write_atomic;
use crate::report::{MethodRow, Series, bars_svg, heatmap_svg, line_svg, matrix_table_md, results_table_md};

/// One method's results.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MethodResult {
    pub method: Strategy,
    /// Metrics over stages (the paper's), percent.
    pub fwt: f64,
    pub nbt: Option<f64>,
    pub auc: f64,
    /// `matrix[p][n]`: success (percent) of the tasks stage n introduced, after stage p (`null`
    /// where n > p).
    pub matrix: Vec<Vec<Option<f64>>>,
    /// Stages whose NBT term was skipped because r_nn = 0 (1-based).
    pub nbt_skipped_stages: Vec<usize>,
    pub by_stage: ClMetrics,
    pub by_task: ClMetrics,
    /// `task_matrix[p][j]` over the tasks in `tasks` order (percent).
    pub task_matrix: Vec<Vec<Option<f64>>>,
    pub tasks: Vec<usize>,
    pub stages_done: usize,
    pub stages: Vec<StageRecord>,
}

/// `results.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Results {
    pub suite: String,
    pub preset: String,
    pub protocol: Protocol,
    /// The commit the run was started at (its stages may span several invocations).
    pub started_at_commit: Option<String>,
    /// The commit that wrote these results.
    pub git_commit: Option<String>,
    pub methods: Vec<MethodResult>,
}

/// The `--json` summary.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub suite: String,
    pub methods: Vec<SummaryRow>,
    pub out: String,
}

/// One method of the `--json` summary.
#[derive(Clone, Debug, Serialize)]
pub struct SummaryRow {
    pub method: String,
    pub fwt: f64,
    pub nbt: Option<f64>,
    pub auc: f64,
    pub matrix: Vec<Vec<Option<f64>>>,
}

fn percent(m: Vec<Vec<Option<f64>>>) -> Vec<Vec<Option<f64>>> {
    m.into_iter().map(|r| r.into_iter().map(|v| v.map(|x| (x * 1000.0).round() / 10.0)).collect()).collect()
}

/// Metrics of one method from its finished stages.
pub fn method_result(
    p: &Protocol,
    method: Strategy,
    stages: Vec<StageRecord>,
) -> anyhow::Result<MethodResult> {
    let mut m = SuccessMatrix::new(p.config.plan.stages.clone());
    for s in &stages {
        m.push_stage(s.rates.clone())?;
    }
    let by_stage = m.by_stage()?;
    let by_task = m.by_task()?;
    Ok(MethodResult {
        method,
        fwt: by_stage.fwt,
        nbt: by_stage.nbt,
        auc: by_stage.auc,
        matrix: percent(m.stage_matrix()),
        nbt_skipped_stages: by_stage.skipped_nbt.iter().map(|u| by_stage.unit_stage[*u] + 1).collect(),
        task_matrix: percent(m.task_matrix()),
        tasks: m.tasks_run(),
        by_stage,
        by_task,
        stages_done: stages.len(),
        stages,
    })
}

/// The current git commit, if the working directory is a git checkout.
pub fn git_commit() -> Option<String> {
    let out = std::process::Command::new("git").args(["rev-parse", "HEAD"]).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Assembles the results of every method.
pub fn collect(
    p: &Protocol,
    started_at_commit: Option<String>,
    per_method: Vec<(Strategy, Vec<StageRecord>)>,
) -> anyhow::Result<Results> {
    let methods =
        per_method.into_iter().map(|(m, s)| method_result(p, m, s)).collect::<anyhow::Result<Vec<_>>>()?;
    Ok(Results {
        suite: p.config.suite.name().into(),
        preset: p.preset.clone(),
        protocol: p.clone(),
        started_at_commit,
        git_commit: git_commit(),
        methods,
    })
}

/// The `--json` summary of `r`.
pub fn summary(r: &Results, out: &Path) -> Summary {
    Summary {
        suite: r.suite.clone(),
        out: out.display().to_string(),
        methods: r
            .methods
            .iter()
            .map(|m| SummaryRow {
                method: m.method.name().into(),
                fwt: m.fwt,
                nbt: m.nbt,
                auc: m.auc,
                matrix: m.matrix.clone(),
            })
            .collect(),
    }
}

fn stage_labels(n: usize) -> Vec<String> {
    (1..=n).map(|s| format!("stage {s}")).collect()
}

/// `results.md`: the Table-1-like summary, each method's success matrix, and the analyses.
pub fn markdown(r: &Results) -> String {
    let p = &r.protocol;
    let rows: Vec<MethodRow> = r
        .methods
        .iter()
        .map(|m| {
            let mut notes = Vec::new();
            if m.stages_done < p.config.plan.len() {
                notes.push(format!("{} of {} stages", m.stages_done, p.config.plan.len()));
            }
            if !m.nbt_skipped_stages.is_empty() {
                notes.push(format!("NBT skips stages {:?} (r_nn = 0)", m.nbt_skipped_stages));
            }
            if m.method == Strategy::Er {
                notes.push("privileged (stores real demos)".into());
            }
            MethodRow {
                method: m.method.label().into(),
                fwt: m.fwt,
                nbt: m.nbt,
                auc: m.auc,
                note: (!notes.is_empty()).then(|| notes.join("; ")),
            }
        })
        .collect();
    let mut md = format!("# Continual learning on {} (preset `{}`)\n\n", r.suite, r.preset);
    let c = &p.config;
    let mix = match c.replay.mix {
        regen_core::continual::ReplayMix::Union => "uniform over new and replay samples".to_string(),
        regen_core::continual::ReplayMix::Fraction(f) => format!("{:.0}% of every batch", f * 100.0),
    };
    let mut generator = match c.replay.seed_phases {
        1 => String::new(),
        n => format!(", {n} seed phases"),
    };
    if let Some(m) = c.replay.max_residual {
        generator += &format!(", chunk replays screened at a {m} m residual");
    }
    md += &format!(
        "Stages {:?}; {} test trials per task at execution horizon {}, temperature {}, {} flow steps; \
         {} demonstrations per task; stage recipe {} steps x batch {} at lr {:e} ({} augmented \
         copies); {} replays per previous task (T_max {}, {} termination, best-of {}{generator}), replay {mix}; base model `{}`; seed {}; started at \
         commit {}, written at {}.\n\n",
        c.plan.stages,
        c.eval.trials,
        c.eval.exec_horizon,
        c.eval.temperature,
        c.eval.flow_steps,
        c.demos_per_task,
        c.finetune.iters,
        c.finetune.batch,
        c.finetune.lr,
        c.finetune.aug_copies,
        c.replay.per_task,
        c.generate.t_max,
        c.generate.termination(),
        c.generate.best_of,
        p.base_model.display(),
        c.seed,
        r.started_at_commit.as_deref().unwrap_or("unknown"),
        r.git_commit.as_deref().unwrap_or("unknown")
    );
    md += "## Metrics over stages (percent)\n\n";
    md += &results_table_md(&r.suite, &rows);
    md += "\n## Metrics over tasks (percent)\n\n";
    let task_rows: Vec<MethodRow> = r
        .methods
        .iter()
        .map(|m| MethodRow {
            method: m.method.label().into(),
            fwt: m.by_task.fwt,
            nbt: m.by_task.nbt,
            auc: m.by_task.auc,
            note: (!m.by_task.skipped_nbt.is_empty())
                .then(|| format!("NBT skips {} tasks with r_nn = 0", m.by_task.skipped_nbt.len())),
        })
        .collect();
    md += &results_table_md(&r.suite, &task_rows);
    md += "\n## Success matrices (rows: after stage p; columns: tasks of stage n; percent)\n\n";
    for m in &r.methods {
        let labels = stage_labels(p.config.plan.len());
        let frac: Vec<Vec<Option<f64>>> =
            m.matrix.iter().map(|r| r.iter().map(|v| v.map(|x| x / 100.0)).collect()).collect();
        md += &matrix_table_md(m.method.label(), &labels, &labels[..m.matrix.len()], &frac);
        md += "\n";
    }
    md += "## Analyses\n\n| Method | Stage | Replay episodes (successes) | Imagined success | Grounded success | PSNR imagined vs rendered (dB) | Action drift |\n|---|---|---|---|---|---|---|\n";
    for m in &r.methods {
        for s in m.stages.iter().filter(|s| s.stage > 1) {
            let replay =
                s.replay.as_ref().map_or("—".into(), |r| format!("{} ({})", r.episodes, r.successes));
            let (im, gr, psnr) = match &s.grounded() {
                Some(g) => (
                    format!("{:.0}%", g.imagined_success_rate * 100.0),
                    format!("{:.0}%", g.grounded_success_rate * 100.0),
                    g.psnr.map_or("—".into(), |v| format!("{v:.1}")),
                ),
                None => ("—".into(), "—".into(), "—".into()),
            };
            let drift = s.drift().map_or("—".into(), |d| format!("{d:.3}"));
            md += &format!(
                "| {} | {} | {replay} | {im} | {gr} | {psnr} | {drift} |\n",
                m.method.label(),
                s.stage
            );
        }
    }
    let checks: Vec<(usize, _)> = r
        .methods
        .iter()
        .flat_map(|m| m.stages.iter().filter_map(|s| s.prune().map(|c| (s.stage, c))))
        .collect();
    if !checks.is_empty() {
        md += "\n## PackNet pruning\n\nEach stage's own tasks before pruning, with the kept entries alone, and after re-training them (percent), and the loss on a fixed batch of the stage's own samples at the same three points.\n\n| Stage | Free entries | Kept | Trials per task | Before | Pruned | Re-trained | Loss before / pruned / re-trained |\n|---|---|---|---|---|---|---|---|\n";
        let pct = |v: Option<f64>| v.map_or("—".into(), |x| format!("{:.1}", x * 100.0));
        for (stage, c) in checks {
            md += &format!(
                "| {stage} | {} | {} | {} | {} | {} | {} | {:.4} / {:.4} / {:.4} |\n",
                c.report.free_before,
                c.report.kept,
                c.trials,
                pct(c.before),
                pct(c.pruned),
                pct(c.retrained),
                c.loss[0],
                c.loss[1],
                c.loss[2]
            );
        }
    }
    md
}

/// Writes `results.json`, `results.md` and `plots/*.svg` into `out`.
pub fn write(out: &Path, r: &Results) -> anyhow::Result<()> {
    write_atomic(&out.join("results.json"), serde_json::to_string_pretty(r)?.as_bytes())?;
    write_atomic(&out.join("results.md"), markdown(r).as_bytes())?;
    let plots = out.join("plots");
    std::fs::create_dir_all(&plots)?;
    let n = r.protocol.config.plan.len();
    for m in &r.methods {
        let frac: Vec<Vec<Option<f64>>> =
            m.matrix.iter().map(|r| r.iter().map(|v| v.map(|x| x / 100.0)).collect()).collect();
        let labels = stage_labels(n);
        let svg = heatmap_svg(
            &format!("{} on {}: success after stage p (rows) of stage n's tasks", m.method.label(), r.suite),
            &labels[..frac.len()],
            &labels,
            &frac,
        );
        write_atomic(&plots.join(format!("matrix-{}.svg", m.method.name())), svg.as_bytes())?;
    }
    // PSNR per stage and imagined vs grounded success (generating methods).
    let generating: Vec<&MethodResult> = r.methods.iter().filter(|m| m.method.generates()).collect();
    if !generating.is_empty() {
        let series: Vec<Series> = generating
            .iter()
            .map(|m| {
                let pts = m
                    .stages
                    .iter()
                    .filter_map(|s| s.grounded().and_then(|g| g.psnr).map(|v| (s.stage as f64, v)))
                    .collect();
                Series::new(m.method.label(), pts)
            })
            .collect();
        let svg = line_svg("PSNR of imagined vs re-rendered frames", "stage", "PSNR (dB)", &series, false);
        write_atomic(&plots.join("psnr-per-stage.svg"), svg.as_bytes())?;
        let mut cats = Vec::new();
        let (mut im, mut gr) = (Vec::new(), Vec::new());
        for m in &generating {
            for s in &m.stages {
                if let Some(g) = &s.grounded() {
                    cats.push(format!("{} s{}", m.method.label(), s.stage));
                    im.push(g.imagined_success_rate * 100.0);
                    gr.push(g.grounded_success_rate * 100.0);
                }
            }
        }
        let svg = bars_svg(
            "Pseudo-trajectories: imagined (value rule) vs grounded (re-executed) success",
            &cats,
            &[("imagined".into(), im), ("grounded".into(), gr)],
            "percent",
        );
        write_atomic(&plots.join("imagined-vs-grounded.svg"), svg.as_bytes())?;
        for m in &generating {
            let mut series = Vec::new();
            let mut task = None;
            for s in &m.stages {
                if let Some(xy) = &s.xy() {
                    if series.is_empty() {
                        series.push(Series::new("demonstrated", xy.demonstrated.clone()).dashed());
                    }
                    series.push(Series::new(format!("imagined, stage {}", s.stage), xy.imagined.clone()));
                    task = Some(xy.task);
                }
            }
            if let Some(t) = task {
                let svg = line_svg(
                    &format!("{}: end-effector XY on previous task {t}", m.method.label()),
                    "x (m)",
                    "y (m)",
                    &series,
                    true,
                );
                write_atomic(&plots.join(format!("xy-{}.svg", m.method.name())), svg.as_bytes())?;
            }
        }
    }
    let drift: Vec<Series> = r
        .methods
        .iter()
        .map(|m| {
            Series::new(
                m.method.label(),
                m.stages.iter().filter_map(|s| s.drift().map(|d| (s.stage as f64, d))).collect(),
            )
        })
        .collect();
    let svg = line_svg("Action-representation drift from the base model", "stage", "mean L2", &drift, false);
    write_atomic(&plots.join("drift.svg"), svg.as_bytes())?;
    Ok(())
}
