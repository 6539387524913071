//! Markdown tables: the paper's Table 1 layout for FWT / NBT / AUC, and success matrices.
//!
//! Numbers have one decimal; a missing or non-finite number prints as `—`. Labels are escaped so a
//! `|` or a line break cannot break the table.

use std::fmt::Write;

/// One method's row of [`results_table_md`]; the metrics are percentages.
#[derive(Clone, Debug, PartialEq)]
pub struct MethodRow {
    /// Method name (e.g. `seq-ft`, `regen`).
    pub method: String,
    /// Forward transfer (higher is better).
    pub fwt: f64,
    /// Negative backward transfer (lower is better); `None` when undefined (no term).
    pub nbt: Option<f64>,
    /// Area under the success curve (higher is better).
    pub auc: f64,
    /// A remark (e.g. "privileged", "NBT skipped stages 3, 5"); adds a Note column to the table.
    pub note: Option<String>,
}

/// Escapes a table cell: `|` becomes `\|`, line breaks become spaces and leading/trailing blanks go.
pub fn escape_cell(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.trim().chars() {
        match ch {
            '|' => out.push_str("\\|"),
            '\n' | '\r' | '\t' => out.push(' '),
            ch => out.push(ch),
        }
    }
    out
}

/// `v` with one decimal, or `—` when missing or non-finite.
fn cell(v: Option<f64>) -> String {
    match v.filter(|v| v.is_finite()) {
        Some(v) => {
            let s = format!("{v:.1}");
            if s == "-0.0" { "0.0".into() } else { s }
        }
        None => "—".into(),
    }
}

/// Appends one table row.
fn row(out: &mut String, cells: impl IntoIterator<Item = String>) {
    out.push('|');
    for c in cells {
        let _ = write!(out, " {c} |");
    }
    out.push('\n');
}

/// The results of `suite` in the layout of the paper's Table 1: a `### suite` heading, then
/// `| Method | FWT ↑ | NBT ↓ | AUC ↑ |` with one row per method (one decimal, `—` for a missing NBT)
/// and a Note column when any row has a note.
pub fn results_table_md(suite: &str, rows: &[MethodRow]) -> String {
    let notes = rows.iter().any(|r| r.note.is_some());
    let mut out = format!("### {}\n\n", escape_cell(suite));
    let mut header: Vec<String> = ["Method", "FWT ↑", "NBT ↓", "AUC ↑"].map(String::from).to_vec();
    let mut align: Vec<String> = ["---", "---:", "---:", "---:"].map(String::from).to_vec();
    if notes {
        header.push("Note".into());
        align.push("---".into());
    }
    row(&mut out, header);
    row(&mut out, align);
    for r in rows {
        let mut cells = vec![escape_cell(&r.method), cell(Some(r.fwt)), cell(r.nbt), cell(Some(r.auc))];
        if notes {
            cells.push(r.note.as_deref().map(escape_cell).unwrap_or_default());
        }
        row(&mut out, cells);
    }
    out
}

/// A success matrix as a table: the corner cell names `method`, one column per `col_labels` entry
/// and one row per `row_labels` entry; `values[row][col]` in `[0, 1]` prints as a percentage with
/// one decimal (`None`, missing or non-finite = `—`). The grid covers the largest of the labels and
/// the values (missing labels are blank).
pub fn matrix_table_md<C: AsRef<str>, R: AsRef<str>>(
    method: &str,
    col_labels: &[C],
    row_labels: &[R],
    values: &[Vec<Option<f64>>],
) -> String {
    let rows = row_labels.len().max(values.len());
    let cols = col_labels.len().max(values.iter().map(Vec::len).max().unwrap_or(0));
    let mut out = String::new();
    let header = std::iter::once(escape_cell(method))
        .chain((0..cols).map(|j| col_labels.get(j).map(|l| escape_cell(l.as_ref())).unwrap_or_default()));
    row(&mut out, header);
    row(&mut out, std::iter::once("---".to_string()).chain((0..cols).map(|_| "---:".to_string())));
    for i in 0..rows {
        let label = row_labels.get(i).map(|l| escape_cell(l.as_ref())).unwrap_or_default();
        let cells = (0..cols)
            .map(|j| cell(values.get(i).and_then(|r| r.get(j).copied().flatten()).map(|v| 100.0 * v)));
        row(&mut out, std::iter::once(label).chain(cells));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cells of a Markdown table row (honouring `\|`).
    fn cells(line: &str) -> Vec<String> {
        let inner =
            line.trim().strip_prefix('|').and_then(|l| l.strip_suffix('|')).expect("row without pipes");
        let mut out = vec![String::new()];
        let mut chars = inner.chars().peekable();
        while let Some(ch) = chars.next() {
            match ch {
                '\\' if chars.peek() == Some(&'|') => {
                    out.last_mut().unwrap().push('|');
                    chars.next();
                }
                '|' => out.push(String::new()),
                ch => out.last_mut().unwrap().push(ch),
            }
        }
        out.into_iter().map(|c| c.trim().to_string()).collect()
    }

    fn table(md: &str) -> Vec<Vec<String>> {
        md.lines().filter(|l| l.starts_with('|')).map(cells).collect()
    }

    #[test]
    fn results_table_like_table_1() {
        let rows = vec![
            MethodRow { method: "seq-ft".into(), fwt: 81.26, nbt: Some(95.04), auc: 30.0, note: None },
            MethodRow { method: "regen".into(), fwt: 80.0, nbt: None, auc: 61.66, note: None },
        ];
        let md = results_table_md("LIBERO-Goal", &rows);
        assert!(md.starts_with("### LIBERO-Goal\n\n"));
        let t = table(&md);
        assert_eq!(t.len(), 4);
        assert!(t.iter().all(|r| r.len() == 4));
        assert_eq!(t[0], ["Method", "FWT ↑", "NBT ↓", "AUC ↑"]);
        assert_eq!(t[2], ["seq-ft", "81.3", "95.0", "30.0"]);
        assert_eq!(t[3], ["regen", "80.0", "—", "61.7"]);
    }

    #[test]
    fn notes_add_a_column_and_pipes_are_escaped() {
        let rows = vec![
            MethodRow {
                method: "er | real".into(),
                fwt: f64::NAN,
                nbt: Some(-0.01),
                auc: 1.0,
                note: Some("privileged\nupper".into()),
            },
            MethodRow { method: "rar".into(), fwt: 1.0, nbt: Some(2.0), auc: 3.0, note: None },
        ];
        let md = results_table_md("a|b", &rows);
        assert!(md.starts_with("### a\\|b"));
        let t = table(&md);
        assert_eq!(t.len(), 4);
        assert!(t.iter().all(|r| r.len() == 5), "{t:?}");
        assert_eq!(t[2], ["er | real", "—", "0.0", "1.0", "privileged upper"]);
        assert_eq!(t[3][4], "");
        assert_eq!(table(&results_table_md("empty", &[])).len(), 2);
    }

    #[test]
    fn matrix_table_shape_and_values() {
        let values =
            vec![vec![Some(0.9)], vec![Some(0.425), Some(1.0)], vec![Some(f64::NAN), None, Some(0.0)]];
        let md = matrix_table_md(
            "seq-ft",
            &["stage 1", "stage 2", "stage 3"],
            &["after 1", "after 2", "after 3"],
            &values,
        );
        let t = table(&md);
        assert_eq!(t.len(), 2 + 3);
        assert!(t.iter().all(|r| r.len() == 4), "{t:?}");
        assert_eq!(t[0], ["seq-ft", "stage 1", "stage 2", "stage 3"]);
        assert_eq!(t[2], ["after 1", "90.0", "—", "—"]);
        assert_eq!(t[3][1], "42.5");
        assert_eq!(t[4], ["after 3", "—", "—", "0.0"]);
        // Ragged input and missing labels.
        let t = table(&matrix_table_md("m", &["a"], &[] as &[&str], &[vec![Some(0.5), Some(0.25)]]));
        assert_eq!(t.len(), 3);
        assert_eq!(t[0], ["m", "a", ""]);
        assert_eq!(t[2], ["", "50.0", "25.0"]);
        let t = table(&matrix_table_md("m", &[] as &[&str], &[] as &[&str], &[]));
        assert_eq!(t, vec![vec!["m".to_string()], vec!["---".to_string()]]);
    }
}
