//! Figure definitions as data (`dashboards/figures.toml`): which series, axes, units, titles,
//! legend. A user adds a figure by adding a `[[figure]]` table.

use serde::Deserialize;

/// The definitions shipped with unstuck (`dashboards/figures.toml`).
pub const DEFAULT_FIGURES: &str = include_str!("../figures.toml");

/// Column names of `friction_stats.csv` a friction figure may plot.
pub const FRICTION_COLUMNS: [&str; 3] = ["std", "mean", "count"];

/// A set of figures.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FigureSet {
    /// The figures, rendered in order.
    #[serde(rename = "figure", default)]
    pub figures: Vec<Figure>,
}

/// Where a figure's data come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// `series.csv`: x is the time column (s).
    Series,
    /// `friction_stats.csv` of one joint: x is the velocity bin.
    Friction,
}

/// One PNG.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Figure {
    /// Output file name without `.png`: letters, digits, `_` and `-`.
    pub file: String,
    /// Title above the panels.
    pub title: String,
    /// Data source.
    pub source: Source,
    /// Image width (px), [200, 4000].
    #[serde(default = "default_width")]
    pub width: u32,
    /// Image height (px), [200, 4000].
    #[serde(default = "default_height")]
    pub height: u32,
    /// Panels per row, [1, 4].
    #[serde(default = "default_columns")]
    pub columns: u32,
    /// Label of every panel's x axis (units in brackets).
    #[serde(default)]
    pub x_label: Option<String>,
    /// Friction figures: the joint, [1, 7] (the paper's Fig. 8 shows joint 3).
    #[serde(default = "default_joint")]
    pub joint: u32,
    /// Series figures: shade the ticks in admittance mode (from the `mode` column).
    #[serde(default = "default_true")]
    pub shade_admittance: bool,
    /// The panels, laid out row by row.
    #[serde(rename = "panel")]
    pub panels: Vec<Panel>,
}

/// One chart inside a figure.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Panel {
    /// Caption; `{j}` is replaced by the joint number in a per-joint panel.
    #[serde(default)]
    pub title: String,
    /// Label of the y axis (units in brackets).
    pub y_label: String,
    /// Repeat this panel for joints 1–7, replacing `{j}` in titles, columns and labels.
    #[serde(default)]
    pub for_each_joint: bool,
    /// The curves.
    #[serde(rename = "line")]
    pub lines: Vec<Line>,
}

/// How a curve is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Style {
    /// A polyline (NaN samples break it).
    #[default]
    Line,
    /// A dashed polyline.
    Dashed,
    /// One bar per velocity bin (friction figures only).
    Bars,
    /// A marker per sample.
    Points,
}

/// One curve.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Line {
    /// Column of the source (`{j}` replaced per joint).
    pub column: String,
    /// Legend entry (`{j}` replaced per joint).
    pub label: String,
    /// Factor applied to the values (e.g. 57.29577951308232 for rad → deg).
    #[serde(default = "default_scale")]
    pub scale: f64,
    /// Colour `#rrggbb`.
    pub color: String,
    /// Drawing style.
    #[serde(default)]
    pub style: Style,
    /// Stroke width (px), [1, 8].
    #[serde(default = "default_stroke")]
    pub stroke: u32,
    /// Angles in rad: remove the ±2π jumps of the wrapped values (before `scale`), so a roll
    /// near ±180° is drawn as one curve.
    #[serde(default)]
    pub unwrap: bool,
}

fn default_width() -> u32 {
    1400
}
fn default_height() -> u32 {
    900
}
fn default_columns() -> u32 {
    1
}
fn default_joint() -> u32 {
    3
}
fn default_true() -> bool {
    true
}
fn default_scale() -> f64 {
    1.0
}
fn default_stroke() -> u32 {
    2
}

/// Parses `#rrggbb`.
pub fn parse_color(text: &str) -> Option<(u8, u8, u8)> {
    let hex = text.strip_prefix('#')?;
    if hex.len() != 6 || !hex.is_ascii() {
        return None;
    }
    let c = |i: usize| u8::from_str_radix(&hex[i..i + 2], 16).ok();
    Some((c(0)?, c(2)?, c(4)?))
}

impl FigureSet {
    /// Parses and validates definitions; the error names the figure and field.
    pub fn parse(text: &str) -> Result<Self, String> {
        let set: FigureSet = toml::from_str(text).map_err(|e| e.to_string())?;
        set.validate()?;
        Ok(set)
    }

    /// The shipped definitions.
    pub fn shipped() -> Self {
        Self::parse(DEFAULT_FIGURES).expect("dashboards/figures.toml is valid (tested)")
    }

    /// Checks every figure: ranges, names, colours, styles that fit the source.
    pub fn validate(&self) -> Result<(), String> {
        let mut seen = std::collections::HashSet::new();
        for (k, f) in self.figures.iter().enumerate() {
            let at = format!("figure[{k}] ({})", f.file);
            if f.file.is_empty()
                || !f
                    .file
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            {
                return Err(format!(
                    "{at}.file: '{}' must be non-empty letters, digits, '_' or '-'",
                    f.file
                ));
            }
            if !seen.insert(f.file.as_str()) {
                return Err(format!("{at}.file: used by an earlier figure"));
            }
            for (name, v) in [("width", f.width), ("height", f.height)] {
                if !(200..=4000).contains(&v) {
                    return Err(format!("{at}.{name}: {v} is outside [200, 4000] px"));
                }
            }
            if !(1..=4).contains(&f.columns) {
                return Err(format!("{at}.columns: {} is outside [1, 4]", f.columns));
            }
            if !(1..=7).contains(&f.joint) {
                return Err(format!("{at}.joint: {} is outside [1, 7]", f.joint));
            }
            if f.panels.is_empty() {
                return Err(format!("{at}.panel: at least one panel is needed"));
            }
            for (p, panel) in f.panels.iter().enumerate() {
                let at = format!("{at}.panel[{p}]");
                if panel.lines.is_empty() {
                    return Err(format!("{at}.line: at least one line is needed"));
                }
                for (l, line) in panel.lines.iter().enumerate() {
                    let at = format!("{at}.line[{l}]");
                    if parse_color(&line.color).is_none() {
                        return Err(format!("{at}.color: '{}' is not #rrggbb", line.color));
                    }
                    if !(line.scale.is_finite() && line.scale != 0.0) {
                        return Err(format!(
                            "{at}.scale: {} must be finite and non-zero",
                            line.scale
                        ));
                    }
                    if !(1..=8).contains(&line.stroke) {
                        return Err(format!("{at}.stroke: {} is outside [1, 8] px", line.stroke));
                    }
                    match f.source {
                        Source::Series if line.style == Style::Bars => {
                            return Err(format!(
                                "{at}.style: bars need source = \"friction\" (velocity bins)"
                            ));
                        }
                        Source::Friction if !FRICTION_COLUMNS.contains(&line.column.as_str()) => {
                            return Err(format!(
                                "{at}.column: '{}' is not one of {FRICTION_COLUMNS:?}",
                                line.column
                            ));
                        }
                        _ => {}
                    }
                }
            }
        }
        Ok(())
    }
}

impl Panel {
    /// The panels this one stands for: itself, or one per joint with `{j}` replaced.
    pub fn expand(&self) -> Vec<Panel> {
        if !self.for_each_joint {
            return vec![self.clone()];
        }
        (1..=7)
            .map(|j| {
                let r = |s: &str| s.replace("{j}", &j.to_string());
                Panel {
                    title: r(&self.title),
                    y_label: r(&self.y_label),
                    for_each_joint: false,
                    lines: self
                        .lines
                        .iter()
                        .map(|l| Line {
                            column: r(&l.column),
                            label: r(&l.label),
                            ..l.clone()
                        })
                        .collect(),
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_definitions_parse_and_name_the_paper_figures() {
        let set = FigureSet::parse(DEFAULT_FIGURES).unwrap();
        let files: Vec<&str> = set.figures.iter().map(|f| f.file.as_str()).collect();
        for want in [
            "fig3_ee_position",
            "fig4_ee_orientation",
            "fig5_joint_velocities",
            "fig8_friction_dispersion",
        ] {
            assert!(files.contains(&want), "{files:?}");
        }
        let fig5 = set
            .figures
            .iter()
            .find(|f| f.file == "fig5_joint_velocities");
        assert_eq!(fig5.unwrap().panels[0].expand().len(), 7);
    }

    #[test]
    fn errors_name_the_figure_and_field() {
        let base = r##"
[[figure]]
file = "a"
title = "A"
source = "series"
[[figure.panel]]
y_label = "y (m)"
[[figure.panel.line]]
column = "ee_x"
label = "x"
color = "#112233"
"##;
        assert!(FigureSet::parse(base).is_ok());
        let bad = |from: &str, to: &str| FigureSet::parse(&base.replace(from, to)).unwrap_err();
        assert!(bad("#112233", "red").contains("figure[0] (a).panel[0].line[0].color"));
        assert!(bad("file = \"a\"", "file = \"a/b\"").contains("figure[0] (a/b).file"));
        assert!(bad("label = \"x\"", "label = \"x\"\nstyle = \"bars\"").contains("bars need"));
        assert!(bad("source = \"series\"", "source = \"friction\"").contains("'ee_x' is not"));
        assert!(bad("title = \"A\"", "title = \"A\"\nwidth = 50").contains(".width: 50"));
        assert!(bad("title = \"A\"", "title = \"A\"\njoint = 8").contains(".joint: 8"));
        assert!(bad("title = \"A\"", "title = \"A\"\ncolour = 1").contains("unknown field"));
        assert!(bad("label = \"x\"", "label = \"x\"\nscale = 0.0").contains(".scale"));
    }

    #[test]
    fn colors_parse() {
        assert_eq!(parse_color("#ff8000"), Some((255, 128, 0)));
        assert_eq!(parse_color("ff8000"), None);
        assert_eq!(parse_color("#ff80"), None);
        assert_eq!(parse_color("#gg0000"), None);
    }
}
