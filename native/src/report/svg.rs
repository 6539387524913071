//! SVG plots as strings: a success-matrix heatmap, line plots (PSNR per stage, XY paths) and grouped
//! bars.
//!
//! The output is deterministic (fixed decimals everywhere, no timestamps) and self-contained (no
//! external fonts or scripts). Non-finite inputs are skipped, never printed.

use std::fmt::Write;

/// Series colours, cycled.
const PALETTE: [&str; 8] =
    ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"];
/// Magnitudes at or above this are treated like non-finite values (they would overflow the scales).
const HUGE: f64 = 1e150;
/// Approximate width of a character per unit of font size.
const CHAR_W: f64 = 0.6;

/// One series of a [`line_svg`] plot.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// `(x, y)` points, drawn in order; a non-finite point breaks the line.
    pub points: Vec<(f64, f64)>,
    /// Dashed line (e.g. the demonstrated path against the predicted one).
    pub dashed: bool,
    /// Optional symmetric error bar per point (`y ± err[i]`; non-finite or negative = none).
    pub err: Option<Vec<f64>>,
}

impl Series {
    /// A solid series without error bars.
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Series {
        Series { name: name.into(), points, dashed: false, err: None }
    }

    /// The same series, dashed.
    pub fn dashed(mut self) -> Series {
        self.dashed = true;
        self
    }

    /// The same series with error bars.
    #[allow(dead_code, reason = "error bars arrive with the multi-seed tables; the plots test them")]
    pub fn with_err(mut self, err: Vec<f64>) -> Series {
        self.err = Some(err);
        self
    }
}

/// Escapes `s` for SVG text and attribute values: `& < > " '` become entities, tabs and line breaks
/// become spaces and other characters that XML 1.0 forbids are dropped.
pub fn escape_xml(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\t' | '\n' | '\r' => out.push(' '),
            c if (c as u32) < 0x20 || c == '\u{FFFE}' || c == '\u{FFFF}' => {}
            c => out.push(c),
        }
    }
    out
}

/// A usable number: finite and not huge.
fn ok(v: f64) -> bool {
    v.is_finite() && v.abs() < HUGE
}

/// A coordinate with one decimal.
fn c(v: f64) -> String {
    num(v, 1)
}

/// `v` with `decimals` decimals, without a negative zero.
fn num(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    if s.starts_with('-') && s[1..].chars().all(|ch| ch == '0' || ch == '.') { s[1..].to_string() } else { s }
}

/// Approximate rendered width of `s` at font size `size`.
fn text_w(s: &str, size: f64) -> f64 {
    s.chars().count() as f64 * size * CHAR_W
}

/// The SVG prologue with a white background.
fn open(out: &mut String, w: f64, h: f64) {
    let _ = write!(
        out,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" \
         font-family=\"sans-serif\">\n<rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"#ffffff\"/>\n",
        w = c(w),
        h = c(h)
    );
}

/// A text element; `extra` holds further attributes.
fn text(out: &mut String, x: f64, y: f64, size: f64, anchor: &str, extra: &str, content: &str) {
    let _ = writeln!(
        out,
        "<text x=\"{}\" y=\"{}\" font-size=\"{}\" text-anchor=\"{anchor}\"{extra}>{}</text>",
        c(x),
        c(y),
        c(size),
        escape_xml(content)
    );
}

/// A line element.
fn line(out: &mut String, (x1, y1): (f64, f64), (x2, y2): (f64, f64), stroke: &str, width: f64, extra: &str) {
    let _ = writeln!(
        out,
        "<line x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"{stroke}\" stroke-width=\"{}\"{extra}/>",
        c(x1),
        c(y1),
        c(x2),
        c(y2),
        c(width)
    );
}

/// A rectangle element.
fn rect(out: &mut String, x: f64, y: f64, w: f64, h: f64, fill: &str, extra: &str) {
    let _ = writeln!(
        out,
        "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"{fill}\"{extra}/>",
        c(x),
        c(y),
        c(w.max(0.0)),
        c(h.max(0.0))
    );
}

/// The title, centred at the top.
fn title_text(out: &mut String, w: f64, title: &str) {
    text(out, w / 2.0, 22.0, 15.0, "middle", " font-weight=\"bold\"", title);
}

/// A linear axis: its range, ticks and tick-label decimals.
#[derive(Clone, Debug, PartialEq)]
struct Axis {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
    decimals: usize,
}

impl Axis {
    /// An axis over `[lo, hi]` (finite, `lo < hi`) with about five "nice" ticks (1, 2, 5 × 10^k);
    /// `extend` widens the range to whole ticks.
    fn new(lo: f64, hi: f64, extend: bool) -> Axis {
        let span = hi - lo;
        let raw = span / 5.0;
        let mag = 10f64.powf(raw.log10().floor());
        let f = raw / mag;
        let step = mag
            * if f <= 1.0 {
                1.0
            } else if f <= 2.0 {
                2.0
            } else if f <= 5.0 {
                5.0
            } else {
                10.0
            };
        if !(ok(step) && step > 0.0) {
            return Axis { lo, hi, ticks: vec![lo, hi], decimals: 2 };
        }
        let (lo, hi) =
            if extend { ((lo / step).floor() * step, (hi / step).ceil() * step) } else { (lo, hi) };
        let first = (lo / step - 1e-9).ceil();
        let last = (hi / step + 1e-9).floor();
        let decimals = if step >= 1.0 { 0 } else { ((-step.log10()).ceil() as usize).min(8) };
        let ticks = if ok(first) && ok(last) && last >= first && last - first <= 50.0 {
            (0..=(last - first) as usize).map(|k| (first + k as f64) * step).collect()
        } else {
            vec![lo, hi]
        };
        Axis { lo, hi, ticks, decimals }
    }

    /// Maps `v` onto `[a, b]` (pixels).
    fn map(&self, v: f64, a: f64, b: f64) -> f64 {
        a + (v - self.lo) / (self.hi - self.lo) * (b - a)
    }
}

/// `(min, max)` of the usable values, padded when degenerate; `(0, 1)` without any.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|&v| ok(v))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        (0.0, 1.0)
    } else if lo == hi {
        let pad = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
        (lo - pad, hi + pad)
    } else {
        (lo, hi)
    }
}

/// Colour of a success value in `[0, 1]` (clamped) on a white-to-blue scale.
fn blues(v: f64) -> String {
    const STOPS: [(f64, [f64; 3]); 3] =
        [(0.0, [247.0, 251.0, 255.0]), (0.5, [107.0, 174.0, 214.0]), (1.0, [8.0, 48.0, 107.0])];
    let v = v.clamp(0.0, 1.0);
    let i = if v <= 0.5 { 0 } else { 1 };
    let (a, ca) = STOPS[i];
    let (b, cb) = STOPS[i + 1];
    let t = (v - a) / (b - a);
    let ch = |k: usize| (ca[k] + (cb[k] - ca[k]) * t).round().clamp(0.0, 255.0) as u8;
    format!("#{:02x}{:02x}{:02x}", ch(0), ch(1), ch(2))
}

/// A success-matrix heatmap: one row per `row_labels` entry (e.g. "after stage p"), one column per
/// `col_labels` entry (e.g. "stage n"), `values[row][col]` in `[0, 1]` printed as a percentage with
/// one decimal in each cell (`None` or non-finite = a blank cell), and a colour scale on the right.
/// Ragged `values` and label lists of other lengths are fine: the grid covers the largest of them.
pub fn heatmap_svg<R: AsRef<str>, C: AsRef<str>>(
    title: &str,
    row_labels: &[R],
    col_labels: &[C],
    values: &[Vec<Option<f64>>],
) -> String {
    const CW: f64 = 60.0;
    const CH: f64 = 30.0;
    const FS: f64 = 11.0;
    let rows = row_labels.len().max(values.len());
    let cols = col_labels.len().max(values.iter().map(Vec::len).max().unwrap_or(0));
    let row_w = row_labels.iter().map(|l| text_w(l.as_ref(), FS)).fold(0.0, f64::max);
    let col_w = col_labels.iter().map(|l| text_w(l.as_ref(), FS)).fold(0.0, f64::max);
    let rotate = col_w > CW - 6.0;
    let ml = (row_w + 16.0).max(40.0);
    let mt = 40.0 + if rotate { col_w * 0.7 + 8.0 } else { 18.0 };
    let grid_w = cols as f64 * CW;
    let grid_h = rows as f64 * CH;
    let bar_h = grid_h.max(100.0);
    let w = (ml + grid_w + 90.0).max(text_w(title, 15.0) + 40.0).max(200.0);
    let h = mt + bar_h + 20.0;
    let mut out = String::new();
    open(&mut out, w, h);
    title_text(&mut out, w, title);
    for (j, l) in col_labels.iter().enumerate() {
        let x = ml + (j as f64 + 0.5) * CW;
        if rotate {
            let extra = format!(" transform=\"rotate(-40 {} {})\"", c(x), c(mt - 6.0));
            text(&mut out, x, mt - 6.0, FS, "start", &extra, l.as_ref());
        } else {
            text(&mut out, x, mt - 6.0, FS, "middle", "", l.as_ref());
        }
    }
    for (i, l) in row_labels.iter().enumerate() {
        text(&mut out, ml - 6.0, mt + (i as f64 + 0.5) * CH + 4.0, FS, "end", "", l.as_ref());
    }
    for i in 0..rows {
        for j in 0..cols {
            let (x, y) = (ml + j as f64 * CW, mt + i as f64 * CH);
            match values.get(i).and_then(|r| r.get(j).copied().flatten()).filter(|&v| ok(v)) {
                Some(v) => {
                    rect(&mut out, x, y, CW, CH, &blues(v), " stroke=\"#ffffff\" stroke-width=\"1\"");
                    let fill = if v > 0.55 { " fill=\"#ffffff\"" } else { " fill=\"#222222\"" };
                    text(&mut out, x + CW / 2.0, y + CH / 2.0 + 4.0, FS, "middle", fill, &num(100.0 * v, 1));
                }
                None => rect(&mut out, x, y, CW, CH, "none", " stroke=\"#e0e0e0\" stroke-width=\"1\""),
            }
        }
    }
    // Colour scale.
    let bx = ml + grid_w + 20.0;
    out.push_str("<defs><linearGradient id=\"scale\" x1=\"0\" y1=\"1\" x2=\"0\" y2=\"0\">");
    for k in 0..=4 {
        let t = k as f64 / 4.0;
        let _ = write!(out, "<stop offset=\"{}\" stop-color=\"{}\"/>", num(t, 2), blues(t));
    }
    out.push_str("</linearGradient></defs>\n");
    rect(&mut out, bx, mt, 14.0, bar_h, "url(#scale)", " stroke=\"#888888\" stroke-width=\"0.5\"");
    for k in 0..=2 {
        let t = k as f64 / 2.0;
        let y = mt + bar_h * (1.0 - t);
        line(&mut out, (bx + 14.0, y), (bx + 18.0, y), "#888888", 1.0, "");
        text(&mut out, bx + 21.0, y + 4.0, 10.0, "start", "", &format!("{}%", num(100.0 * t, 0)));
    }
    out.push_str("</svg>\n");
    out
}

/// Plot frame shared by [`line_svg`] and [`bars_svg`]: grid, frame, ticks and axis labels.
struct Frame {
    ml: f64,
    mt: f64,
    pw: f64,
    ph: f64,
}

impl Frame {
    fn px(&self, ax: &Axis, x: f64) -> f64 {
        ax.map(x, self.ml, self.ml + self.pw)
    }

    fn py(&self, ay: &Axis, y: f64) -> f64 {
        ay.map(y, self.mt + self.ph, self.mt)
    }

    /// Draws the y grid and ticks, the x ticks (when `ax` is given), the frame and the axis labels.
    fn draw(&self, out: &mut String, ax: Option<&Axis>, ay: &Axis, x_label: &str, y_label: &str) {
        let bottom = self.mt + self.ph;
        for &t in &ay.ticks {
            let y = self.py(ay, t);
            line(out, (self.ml, y), (self.ml + self.pw, y), "#e6e6e6", 1.0, "");
            line(out, (self.ml - 4.0, y), (self.ml, y), "#444444", 1.0, "");
            text(out, self.ml - 7.0, y + 4.0, 11.0, "end", "", &num(t, ay.decimals));
        }
        if let Some(ax) = ax {
            for &t in &ax.ticks {
                let x = self.px(ax, t);
                line(out, (x, self.mt), (x, bottom), "#e6e6e6", 1.0, "");
                line(out, (x, bottom), (x, bottom + 4.0), "#444444", 1.0, "");
                text(out, x, bottom + 17.0, 11.0, "middle", "", &num(t, ax.decimals));
            }
        }
        rect(out, self.ml, self.mt, self.pw, self.ph, "none", " stroke=\"#444444\" stroke-width=\"1\"");
        text(out, self.ml + self.pw / 2.0, bottom + 38.0, 12.0, "middle", "", x_label);
        let (x, y) = (16.0, self.mt + self.ph / 2.0);
        let extra = format!(" transform=\"rotate(-90 {} {})\"", c(x), c(y));
        text(out, x, y, 12.0, "middle", &extra, y_label);
    }
}

/// Draws a legend at `(x, y)`: one entry per `(name, colour, dashed, swatch is a box)`.
fn legend(out: &mut String, x: f64, y: f64, entries: &[(&str, &str, bool, bool)]) {
    for (i, &(name, colour, dashed, boxed)) in entries.iter().enumerate() {
        let yy = y + i as f64 * 18.0;
        if boxed {
            rect(out, x, yy - 6.0, 16.0, 10.0, colour, "");
        } else {
            let dash = if dashed { " stroke-dasharray=\"6 4\"" } else { "" };
            line(out, (x, yy - 1.0), (x + 22.0, yy - 1.0), colour, 2.0, dash);
        }
        text(out, x + 28.0, yy + 3.0, 11.0, "start", "", name);
    }
}

/// Legend width for `names`.
fn legend_w<'a>(names: impl Iterator<Item = &'a str>) -> f64 {
    names.map(|n| text_w(n, 11.0)).fold(0.0, f64::max).clamp(30.0, 220.0) + 50.0
}

/// A line plot of `series` with ticked axes and a legend: e.g. PSNR per stage (x = stage, with
/// error bars) or XY end-effector paths (predicted solid, demonstrated dashed) where `equal_axes`
/// gives both axes the same scale. Non-finite points are skipped (they break the line); a series'
/// lone point is drawn as a marker, as are all points of series with at most 40.
pub fn line_svg(title: &str, x_label: &str, y_label: &str, series: &[Series], equal_axes: bool) -> String {
    let lw = if series.is_empty() { 20.0 } else { legend_w(series.iter().map(|s| s.name.as_str())) };
    let frame = Frame { ml: 72.0, mt: 40.0, pw: 500.0, ph: 320.0 };
    let w = frame.ml + frame.pw + lw;
    let h = frame.mt + frame.ph + 56.0;
    let finite = |&(x, y): &(f64, f64)| ok(x) && ok(y);
    let pts = || series.iter().flat_map(|s| s.points.iter().copied().filter(finite));
    let errs = || {
        series.iter().flat_map(|s| {
            let err = s.err.as_deref().unwrap_or(&[]);
            s.points
                .iter()
                .zip(err)
                .filter(|(p, e)| finite(p) && ok(**e) && **e >= 0.0)
                .flat_map(|(p, e)| [p.1 - e, p.1 + e])
        })
    };
    let any = pts().next().is_some();
    let (mut xlo, mut xhi) = range(pts().map(|p| p.0));
    let (mut ylo, mut yhi) = range(pts().map(|p| p.1).chain(errs()));
    if equal_axes {
        let u = ((xhi - xlo) / frame.pw).max((yhi - ylo) / frame.ph) * 1.04;
        let (cx, cy) = ((xlo + xhi) / 2.0, (ylo + yhi) / 2.0);
        (xlo, xhi) = (cx - u * frame.pw / 2.0, cx + u * frame.pw / 2.0);
        (ylo, yhi) = (cy - u * frame.ph / 2.0, cy + u * frame.ph / 2.0);
    }
    let ax = Axis::new(xlo, xhi, !equal_axes);
    let ay = Axis::new(ylo, yhi, !equal_axes);
    let mut out = String::new();
    open(&mut out, w, h);
    title_text(&mut out, w, title);
    frame.draw(&mut out, Some(&ax), &ay, x_label, y_label);
    if !any {
        text(
            &mut out,
            frame.ml + frame.pw / 2.0,
            frame.mt + frame.ph / 2.0,
            13.0,
            "middle",
            " fill=\"#888888\"",
            "no data",
        );
    }
    let mut entries = Vec::new();
    for (k, s) in series.iter().enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        let dash = if s.dashed { " stroke-dasharray=\"6 4\"" } else { "" };
        let markers = s.points.iter().filter(|p| finite(p)).count() <= 40;
        for run in s.points.split(|p| !finite(p)).filter(|r| !r.is_empty()) {
            if run.len() >= 2 {
                let coords: Vec<String> = run
                    .iter()
                    .map(|&(x, y)| format!("{},{}", c(frame.px(&ax, x)), c(frame.py(&ay, y))))
                    .collect();
                let _ = writeln!(
                    out,
                    "<polyline points=\"{}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"2\" \
                     stroke-linejoin=\"round\"{dash}/>",
                    coords.join(" ")
                );
            }
            if markers || run.len() == 1 {
                for &(x, y) in run {
                    let _ = writeln!(
                        out,
                        "<circle cx=\"{}\" cy=\"{}\" r=\"3\" fill=\"{colour}\"/>",
                        c(frame.px(&ax, x)),
                        c(frame.py(&ay, y))
                    );
                }
            }
        }
        if let Some(err) = &s.err {
            for (&(x, y), &e) in s.points.iter().zip(err) {
                if !(finite(&(x, y)) && ok(e) && e >= 0.0) {
                    continue;
                }
                let (px, lo, hi) = (frame.px(&ax, x), frame.py(&ay, y - e), frame.py(&ay, y + e));
                line(&mut out, (px, lo), (px, hi), colour, 1.2, "");
                line(&mut out, (px - 4.0, lo), (px + 4.0, lo), colour, 1.2, "");
                line(&mut out, (px - 4.0, hi), (px + 4.0, hi), colour, 1.2, "");
            }
        }
        entries.push((s.name.as_str(), colour, s.dashed, false));
    }
    legend(&mut out, frame.ml + frame.pw + 16.0, frame.mt + 10.0, &entries);
    out.push_str("</svg>\n");
    out
}

/// Grouped bars: one group per category, one bar per series (`(name, values)`, `values[i]` for
/// category `i`; missing or non-finite values draw no bar), value labels on the bars, a y axis from
/// zero and a legend. E.g. imagined vs grounded success per stage.
pub fn bars_svg<C: AsRef<str>>(
    title: &str,
    categories: &[C],
    series: &[(String, Vec<f64>)],
    y_label: &str,
) -> String {
    let lw = if series.is_empty() { 20.0 } else { legend_w(series.iter().map(|s| s.0.as_str())) };
    let ncat = categories.len().max(series.iter().map(|s| s.1.len()).max().unwrap_or(0));
    let cat_w = categories.iter().map(|l| text_w(l.as_ref(), 11.0)).fold(0.0, f64::max);
    let group = (500.0 / ncat.max(1) as f64).max(24.0);
    let rotate = cat_w > group - 4.0;
    let frame = Frame { ml: 72.0, mt: 40.0, pw: group * ncat.max(1) as f64, ph: 300.0 };
    let mb = if rotate { cat_w * 0.7 + 44.0 } else { 56.0 };
    let w = frame.ml + frame.pw + lw;
    let h = frame.mt + frame.ph + mb;
    let vals = || series.iter().flat_map(|s| s.1.iter().take(ncat).copied()).filter(|&v| ok(v));
    let lo = vals().fold(0.0, f64::min);
    let hi = vals().fold(0.0, f64::max);
    // Headroom for the value labels.
    let (lo, hi) = if lo == hi { (0.0, 1.0) } else { (lo * 1.08, hi * 1.08) };
    let ay = Axis::new(lo, hi, true);
    let mut out = String::new();
    open(&mut out, w, h);
    title_text(&mut out, w, title);
    let bottom = frame.mt + frame.ph;
    frame.draw(&mut out, None, &ay, "", y_label);
    let nser = series.len().max(1) as f64;
    let bar_w = group * 0.8 / nser;
    let decimals = (ay.decimals + 1).min(3);
    let zero = frame.py(&ay, 0.0);
    for (i, l) in categories.iter().enumerate() {
        let x = frame.ml + (i as f64 + 0.5) * group;
        if rotate {
            let extra = format!(" transform=\"rotate(-40 {} {})\"", c(x), c(bottom + 14.0));
            text(&mut out, x, bottom + 14.0, 11.0, "end", &extra, l.as_ref());
        } else {
            text(&mut out, x, bottom + 17.0, 11.0, "middle", "", l.as_ref());
        }
    }
    let mut entries = Vec::new();
    for (k, (name, values)) in series.iter().enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        for (i, &v) in values.iter().take(ncat).enumerate() {
            if !ok(v) {
                continue;
            }
            let x = frame.ml + i as f64 * group + group * 0.1 + k as f64 * bar_w;
            let y = frame.py(&ay, v);
            rect(&mut out, x, y.min(zero), bar_w, (y - zero).abs(), colour, "");
            if bar_w >= 14.0 {
                let ty = if v >= 0.0 { y - 3.0 } else { y + 11.0 };
                text(&mut out, x + bar_w / 2.0, ty, 9.0, "middle", "", &num(v, decimals));
            }
        }
        entries.push((name.as_str(), colour, false, true));
    }
    line(&mut out, (frame.ml, zero), (frame.ml + frame.pw, zero), "#444444", 1.0, "");
    legend(&mut out, frame.ml + frame.pw + 16.0, frame.mt + 10.0, &entries);
    out.push_str("</svg>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Checks that `svg` is well-formed XML in the subset we write: balanced tags, quoted
    /// attributes, known entities only, one `svg` root, no `NaN`/`inf`; returns the element names.
    pub(crate) fn check_xml(svg: &str) -> Vec<String> {
        let mut stack: Vec<String> = Vec::new();
        let mut names = Vec::new();
        let mut roots = 0;
        let mut rest = svg;
        let check_text = |t: &str| {
            let mut parts = t.split('&');
            parts.next();
            for p in parts {
                assert!(
                    ["amp;", "lt;", "gt;", "quot;", "apos;"].iter().any(|e| p.starts_with(e)),
                    "bad entity in {t:?}"
                );
            }
            assert!(!t.contains('>'), "raw > in text {t:?}");
        };
        while let Some(start) = rest.find('<') {
            check_text(&rest[..start]);
            let end = rest[start..].find('>').expect("unterminated tag") + start;
            let tag = &rest[start + 1..end];
            assert!(!tag.contains('<'), "nested < in tag {tag:?}");
            assert_eq!(tag.matches('"').count() % 2, 0, "unbalanced quotes in {tag:?}");
            for value in tag.split('"').skip(1).step_by(2) {
                check_text(value);
            }
            if let Some(name) = tag.strip_prefix('/') {
                assert_eq!(stack.pop().as_deref(), Some(name.trim()), "mismatched close tag");
            } else {
                let name: String = tag.chars().take_while(|ch| !ch.is_whitespace() && *ch != '/').collect();
                assert!(!name.is_empty(), "empty tag name");
                if stack.is_empty() {
                    roots += 1;
                    assert_eq!(name, "svg");
                }
                names.push(name.clone());
                if !tag.ends_with('/') {
                    stack.push(name);
                }
            }
            rest = &rest[end + 1..];
        }
        check_text(rest);
        assert!(stack.is_empty(), "unclosed tags {stack:?}");
        assert_eq!(roots, 1);
        assert!(!svg.contains("NaN") && !svg.contains("inf"), "non-finite number in output");
        names
    }

    #[test]
    fn checker_rejects_broken_xml() {
        for bad in
            ["<svg><g></svg>", "<svg a=\"1></svg>", "<svg>&nope;</svg>", "<svg></svg><svg></svg>", "<svg>"]
        {
            assert!(std::panic::catch_unwind(|| check_xml(bad)).is_err(), "{bad}");
        }
    }

    #[test]
    fn escape_xml_escapes_markup() {
        assert_eq!(escape_xml("a<b & \"c\" 'd'>\n\u{1}"), "a&lt;b &amp; &quot;c&quot; &apos;d&apos;&gt; ");
    }

    #[test]
    fn heatmap_has_labels_values_and_blanks() {
        let values = vec![vec![Some(0.9), None], vec![Some(0.42), Some(1.0)]];
        let svg = heatmap_svg(
            "Goal <seq-ft>",
            &["after stage 1", "after stage 2"],
            &["stage 1", "stage 2"],
            &values,
        );
        let names = check_xml(&svg);
        assert!(svg.contains("Goal &lt;seq-ft&gt;"));
        for s in [
            "after stage 1",
            "after stage 2",
            "stage 1",
            "stage 2",
            ">90.0<",
            ">42.0<",
            ">100.0<",
            "0%",
            "100%",
        ] {
            assert!(svg.contains(s), "missing {s}");
        }
        assert!(names.iter().any(|n| n == "linearGradient"));
        // Three filled cells and a blank one.
        assert_eq!(svg.matches("stroke=\"#e0e0e0\"").count(), 1);
        assert_eq!(heatmap_svg("t", &["a"], &["b"], &values), heatmap_svg("t", &["a"], &["b"], &values));
    }

    #[test]
    fn heatmap_handles_empty_nan_and_long_labels() {
        let empty: &[&str] = &[];
        check_xml(&heatmap_svg("", empty, empty, &[]));
        let svg = heatmap_svg("x", &["r"], &["a very long column label"], &[vec![Some(f64::NAN), Some(2.0)]]);
        check_xml(&svg);
        assert!(svg.contains("rotate(-40"));
        assert!(svg.contains(">200.0<"));
    }

    #[test]
    fn line_plot_has_axes_legend_and_series() {
        let psnr = Series::new("ReGen", vec![(1.0, 22.5), (2.0, 21.0), (3.0, 20.25)]).with_err(vec![
            0.5,
            0.4,
            f64::NAN,
        ]);
        let rar = Series::new("RaR & co", vec![(1.0, 20.0), (2.0, 18.0), (3.0, 15.0)]).dashed();
        let svg = line_svg("PSNR per stage", "stage", "PSNR (dB)", &[psnr, rar], false);
        check_xml(&svg);
        for s in ["PSNR per stage", "stage", "PSNR (dB)", "ReGen", "RaR &amp; co", "stroke-dasharray"] {
            assert!(svg.contains(s), "missing {s}");
        }
        assert_eq!(svg.matches("<polyline").count(), 2);
        assert_eq!(svg.matches("<circle").count(), 6);
        // Two error bars of three lines each.
        assert_eq!(svg.matches("stroke-width=\"1.2\"").count(), 6);
        // Nice ticks cover the range.
        assert!(svg.contains(">14<") && svg.contains(">24<"));
    }

    #[test]
    fn line_plot_handles_empty_single_and_nan() {
        check_xml(&line_svg("empty", "x", "y", &[], false));
        let svg = line_svg("none", "x", "y", &[Series::new("s", vec![])], true);
        check_xml(&svg);
        assert!(svg.contains("no data"));
        let svg = line_svg("one", "x", "y", &[Series::new("s", vec![(3.0, 3.0)])], false);
        check_xml(&svg);
        assert_eq!(svg.matches("<circle").count(), 1);
        let pts =
            vec![(0.0, 0.0), (1.0, f64::NAN), (2.0, 1.0), (3.0, 2.0), (f64::INFINITY, 1.0), (1e300, 1.0)];
        let svg = line_svg("nan", "x", "y", &[Series::new("s", pts).with_err(vec![1.0])], false);
        check_xml(&svg);
        assert_eq!(svg.matches("<polyline").count(), 1);
        // The lone point before the NaN is a marker; the run of two is a line with markers.
        assert_eq!(svg.matches("<circle").count(), 3);
    }

    #[test]
    fn equal_axes_use_one_scale() {
        let pred = Series::new(
            "predicted",
            (0..100).map(|i| (i as f64 * 0.01, 0.1 * (i as f64 * 0.1).sin())).collect(),
        );
        let demo = Series::new("demonstrated", vec![(0.0, 0.0), (1.0, 0.0)]).dashed();
        let svg = line_svg("XY path", "x (m)", "y (m)", &[pred, demo], true);
        check_xml(&svg);
        // Many points: no markers except on the short series.
        assert_eq!(svg.matches("<circle").count(), 2);
        let (x0, x1) = (0.0, 1.0);
        let ax = Axis::new(x0, x1, false);
        assert_eq!(ax.ticks.len(), 6);
        // Equal axes: pixels per unit match; check via the demonstrated line (1 m wide).
        let line =
            svg.lines().find(|l| l.contains("stroke-dasharray") && l.starts_with("<polyline")).unwrap();
        let pts: Vec<f64> =
            line.split('"').nth(1).unwrap().split([' ', ',']).map(|v| v.parse().unwrap()).collect();
        let px_per_m = pts[2] - pts[0];
        assert!(px_per_m > 400.0 && px_per_m <= 500.0, "{px_per_m}");
    }

    #[test]
    fn bars_have_groups_values_and_legend() {
        let cats = ["stage 2", "stage 3"];
        let series =
            vec![("imagined".to_string(), vec![0.8, 0.6]), ("grounded".to_string(), vec![0.7, f64::NAN])];
        let svg = bars_svg("Grounded check", &cats, &series, "success");
        check_xml(&svg);
        for s in
            ["Grounded check", "stage 2", "stage 3", "imagined", "grounded", "success", ">0.80<", ">0.70<"]
        {
            assert!(svg.contains(s), "missing {s}");
        }
        // Three bars plus two legend swatches.
        let filled = |l: &&str| {
            l.starts_with("<rect") && PALETTE[..2].iter().any(|p| l.contains(&format!("fill=\"{p}\"")))
        };
        let bars = svg.lines().filter(filled).count();
        assert_eq!(bars, 5);
        check_xml(&bars_svg("", &[] as &[&str], &[], ""));
        check_xml(&bars_svg("neg", &["a"], &[("s".to_string(), vec![-2.0, 3.0])], "v"));
        check_xml(&bars_svg("nan", &["a"], &[("s".to_string(), vec![f64::NAN])], "v"));
    }

    #[test]
    fn axis_ticks_are_nice() {
        let ax = Axis::new(0.13, 0.87, true);
        assert_eq!((ax.lo, ax.hi, ax.decimals), (0.0, 1.0, 1));
        assert_eq!(ax.ticks.len(), 6);
        let ax = Axis::new(-3.0, 47.0, true);
        assert_eq!(ax.ticks, vec![-10.0, 0.0, 10.0, 20.0, 30.0, 40.0, 50.0]);
        assert_eq!(num(-0.0001, 2), "0.00");
        let (lo, hi) = range([f64::NAN, 2.0].into_iter());
        assert!((lo - 1.8).abs() < 1e-12 && (hi - 2.2).abs() < 1e-12);
        assert_eq!(range(std::iter::empty()), (0.0, 1.0));
    }
}
