//! Real replay for ER: which stored demonstrations of the previous tasks are replayed.

use std::collections::BTreeMap;

use crate::data::Episode;

/// Up to `per_task` demonstrations of each task in `previous` (the same per-task count as ReGen's
/// pseudo-trajectories), the lowest init ids first so the choice is the same for every run; tasks
/// without demonstrations contribute none.
pub fn select_real_replay<'a>(demos: &'a [Episode], previous: &[usize], per_task: usize) -> Vec<&'a Episode> {
    let mut by_task: BTreeMap<usize, Vec<&Episode>> = BTreeMap::new();
    for ep in demos.iter().filter(|e| previous.contains(&e.meta.task)) {
        by_task.entry(ep.meta.task).or_default().push(ep);
    }
    let mut out = Vec::new();
    for (_, mut eps) in by_task {
        eps.sort_by_key(|e| e.meta.init_id.unwrap_or(u64::MAX));
        out.extend(eps.into_iter().take(per_task));
    }
    out
}
