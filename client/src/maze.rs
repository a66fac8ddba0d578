//! The PointMaze geometry (docs/algorithms.md §9.1) and the `stirl plot-maze`
//! picture: the maze, rollouts of a policy, and optionally a learned reward
//! as a heat map (the paper's Fig. 9).
//!
//! Where the geometry comes from: the env itself is Python
//! (`worker-py/src/stirl_worker/envs_custom/layouts.py`, `MAZE_VARIANTS`), and
//! the datasets carry no description of it. Rather than make the server or the
//! dataset format carry geometry, this file keeps a Rust table of the six
//! layouts, and the table is checked against the Python one: `stirl plot-maze
//! --print-layouts` prints [`layouts_json`], every field and derived rectangle of
//! `MazeLayout.to_dict()`, and `tests/test_plot_maze.py` compares it with
//! `MAZE_VARIANTS` key by key (the same env ids, the same field names, the same
//! numbers). A change to the Python geometry that is not made here too fails
//! that test, so the two cannot drift apart silently.

use crate::plot;
use crate::rollouts::Rollouts;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// `(x0, y0, x1, y1)` in arena coordinates.
pub type Rect = [f64; 4];

/// As `layouts.py`: the unit square, walled on its border.
pub const ARENA: Rect = [0.0, 0.0, 1.0, 1.0];
pub const START: (f64, f64) = (0.5, 0.1);
/// Uniform, per coordinate.
pub const START_NOISE: f64 = 0.02;
pub const GOAL: (f64, f64) = (0.5, 0.8);
/// The goal disc's radius; success: ending inside it.
pub const GOAL_RADIUS: f64 = 0.1;
pub const POINT_RADIUS: f64 = 0.03;
pub const WALL_THICKNESS: f64 = 0.04;

/// The edge the inner wall is attached to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Anchor {
    Left,
    Right,
}

/// One variant's geometry (`MazeLayout` in `layouts.py`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    pub env: &'static str,
    pub anchored: Anchor,
    /// ℓ, the inner wall's length along x.
    pub length: f64,
    /// h, the inner wall's centre line.
    pub height: f64,
}

/// The six variants of docs/algorithms.md §9.1, as `MAZE_VARIANTS`.
pub const LAYOUTS: [Layout; 6] = [
    Layout { env: "stirl/PointMaze-v0", anchored: Anchor::Left, length: 2.0 / 3.0, height: 1.0 / 2.0 },
    Layout { env: "stirl/PointMazeI-v0", anchored: Anchor::Left, length: 2.0 / 3.0, height: 1.0 / 3.0 },
    Layout { env: "stirl/PointMazeII-v0", anchored: Anchor::Left, length: 2.0 / 3.0, height: 2.0 / 3.0 },
    Layout { env: "stirl/PointMazeIII-v0", anchored: Anchor::Left, length: 1.0 / 3.0, height: 1.0 / 2.0 },
    Layout { env: "stirl/PointMazeIV-v0", anchored: Anchor::Right, length: 2.0 / 3.0, height: 1.0 / 2.0 },
    Layout { env: "stirl/PointMazeV-v0", anchored: Anchor::Right, length: 1.0 / 3.0, height: 1.0 / 2.0 },
];

impl Layout {
    /// The inner wall's rectangle.
    pub fn wall(&self) -> Rect {
        let half = WALL_THICKNESS / 2.0;
        let (x0, x1) = match self.anchored {
            Anchor::Left => (0.0, self.length),
            Anchor::Right => (1.0 - self.length, 1.0),
        };
        [x0, self.height - half, x1, self.height + half]
    }

    /// The x interval of the opening beside the inner wall's free end.
    pub fn gap(&self) -> (f64, f64) {
        match self.anchored {
            Anchor::Left => (self.length, 1.0),
            Anchor::Right => (0.0, 1.0 - self.length),
        }
    }

    /// The four border walls, just outside the arena: bottom, top, left, right.
    pub fn border_walls(&self) -> [Rect; 4] {
        let t = WALL_THICKNESS;
        let [x0, y0, x1, y1] = ARENA;
        [[x0 - t, y0 - t, x1 + t, y0], [x0 - t, y1, x1 + t, y1 + t], [x0 - t, y0, x0, y1], [x1, y0, x1 + t, y1]]
    }

    /// The fields of `MazeLayout.to_dict()`, with the same names.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "anchored": match self.anchored { Anchor::Left => "left", Anchor::Right => "right" },
            "length": self.length,
            "height": self.height,
            "arena": ARENA,
            "start": [START.0, START.1],
            "start_noise": START_NOISE,
            "goal": [GOAL.0, GOAL.1],
            "goal_radius": GOAL_RADIUS,
            "point_radius": POINT_RADIUS,
            "wall_thickness": WALL_THICKNESS,
            "wall": self.wall(),
            "gap": [self.gap().0, self.gap().1],
            "border_walls": self.border_walls(),
        })
    }
}

/// Every layout by env id (what `--print-layouts` prints).
pub fn layouts_json() -> serde_json::Value {
    serde_json::Value::Object(LAYOUTS.iter().map(|l| (l.env.to_string(), l.to_json())).collect())
}

/// The layout of `env`, or the refusal naming the job and its env.
pub fn layout_of(job: &str, env: &str) -> anyhow::Result<&'static Layout> {
    LAYOUTS.iter().find(|l| l.env == env).ok_or_else(|| anyhow::anyhow!("plot-maze draws stirl/PointMaze* envs; job {job} is on {env}"))
}

/// The `(x, y)` path of each episode, `s_0` to `s_len` (the state at absorption).
pub fn positions(data: &Rollouts) -> Vec<Vec<(f64, f64)>> {
    let (n, t1, d) = data.obs.dim();
    assert!(d >= 2, "PointMaze observations start with (x, y)");
    (0..n).map(|i| (0..=(data.lengths[i] as usize).min(t1 - 1)).map(|t| (data.obs[[i, t, 0]] as f64, data.obs[[i, t, 1]] as f64)).collect()).collect()
}

/// Episodes whose last position is within the success radius of the goal (`info["is_success"]`).
pub fn successes(paths: &[Vec<(f64, f64)>]) -> usize {
    paths.iter().filter(|p| p.last().is_some_and(|&(x, y)| (x - GOAL.0).hypot(y - GOAL.1) <= GOAL_RADIUS)).count()
}

/// `r` over an `n × n` grid of the arena's cell centres.
#[derive(Debug, Clone, PartialEq)]
pub struct Heat {
    pub n: usize,
    /// Row-major from the bottom row: `values[j * n + i]` at [`Heat::centre`]`(i, j)`.
    pub values: Vec<f64>,
    /// What the colours show, e.g. `r_θ(x, y, 0, 0)`.
    pub label: String,
}

impl Heat {
    /// The centre of cell `(i, j)` (column i along x, row j along y).
    pub fn centre(n: usize, i: usize, j: usize) -> (f64, f64) {
        let size = |lo: f64, hi: f64, k: usize| lo + (hi - lo) * (k as f64 + 0.5) / n as f64;
        (size(ARENA[0], ARENA[2], i), size(ARENA[1], ARENA[3], j))
    }

    /// Every cell centre, in `values` order.
    pub fn centres(n: usize) -> Vec<(f64, f64)> {
        (0..n).flat_map(|j| (0..n).map(move |i| Heat::centre(n, i, j))).collect()
    }

    fn cell(&self, i: usize, j: usize) -> Rect {
        let (w, h) = ((ARENA[2] - ARENA[0]) / self.n as f64, (ARENA[3] - ARENA[1]) / self.n as f64);
        [ARENA[0] + w * i as f64, ARENA[1] + h * j as f64, ARENA[0] + w * (i + 1) as f64, ARENA[1] + h * (j + 1) as f64]
    }

    /// The finite range of the values (`(0, 1)` when there is none; widened when flat).
    pub fn range(&self) -> (f64, f64) {
        let (lo, hi) = self.values.iter().filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        if lo > hi {
            (0.0, 1.0)
        } else if hi - lo < 1e-12 {
            (lo - 0.5, hi + 0.5)
        } else {
            (lo, hi)
        }
    }
}

/// Viridis, by linear interpolation between five of its colours; `v` in [0, 1].
pub fn viridis(v: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 5] = [(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)];
    let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
    let x = v * (STOPS.len() - 1) as f64;
    let k = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - k as f64;
    let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * f).round() as u8;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Size of the picture, in pixels: a title band, the square maze, a legend column.
pub const WIDTH: u32 = 1000;
pub const HEIGHT: u32 = 840;
const TITLE_BAND: u32 = 40;
/// The maze panel is `MAZE_PANEL × MAZE_PANEL`, below the title; the legend is to its right.
const MAZE_PANEL: u32 = HEIGHT - TITLE_BAND;
const MARGIN: u32 = 12;
const LABEL_AREA: u32 = 44;
/// The world square shown: the arena, its border walls and a little room around them.
pub const VIEW: (f64, f64) = (ARENA[0] - WALL_THICKNESS - 0.02, ARENA[2] + WALL_THICKNESS + 0.02);

pub const FLOOR: RGBColor = RGBColor(230, 230, 230); // the MuJoCo floor, rgba 0.9 0.9 0.9
pub const BORDER: RGBColor = RGBColor(102, 102, 102); // border walls, 0.4 0.4 0.4
pub const WALL: RGBColor = RGBColor(153, 77, 51); // the inner wall, 0.6 0.3 0.2
pub const GOAL_COLOR: RGBColor = RGBColor(255, 230, 0); // the goal site, 1 0.9 0
pub const START_COLOR: RGBColor = RGBColor(26, 77, 230); // the point, 0.1 0.3 0.9
/// Rollout colours, cycled: Tableau 10 less its yellow-greens (the goal is yellow)
/// and its blue (the start box), the strongest first.
pub const PATH_COLORS: [RGBColor; 7] = [
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(0, 0, 0),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
];

/// The colour of rollout `k`.
pub fn path_color(k: usize) -> RGBColor {
    PATH_COLORS[k % PATH_COLORS.len()]
}

/// Where the arena's world coordinates land in the picture: `VIEW` on both axes
/// maps to `left..right` and `bottom..top` (pixel rows grow downwards, so y
/// points up), the same number of pixels each way.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub left: i32,
    pub right: i32,
    pub bottom: i32,
    pub top: i32,
}

impl Frame {
    /// The frame the layout constants give: the maze panel less its margin and
    /// the label areas (left and bottom), `side × side` pixels: `left..=right`
    /// and `top..=bottom`.
    pub fn expected() -> Frame {
        let side = (MAZE_PANEL - 2 * MARGIN - LABEL_AREA) as i32;
        let left = (MARGIN + LABEL_AREA) as i32;
        let top = (TITLE_BAND + MARGIN) as i32;
        Frame { left, right: left + side - 1, bottom: top + side - 1, top }
    }

    /// The pixel of world point `(x, y)`, rounded as plotters rounds
    /// (`RangedCoordf64::map`: towards the range's start, with a 1e-3 pixel nudge).
    pub fn to_pixel(&self, (x, y): (f64, f64)) -> (i32, i32) {
        let (lo, hi) = VIEW;
        let (fx, fy) = ((x - lo) / (hi - lo), (y - lo) / (hi - lo));
        let px = self.left + ((self.right - self.left) as f64 * fx + 1e-3).floor() as i32;
        let py = self.bottom + ((self.top - self.bottom) as f64 * fy - 1e-3).ceil() as i32;
        (px, py)
    }
}

/// What one picture shows.
pub struct Picture<'a> {
    pub layout: &'a Layout,
    pub title: String,
    pub paths: &'a [Vec<(f64, f64)>],
    pub heat: Option<&'a Heat>,
    /// Extra lines for the legend column (e.g. the success count).
    pub notes: Vec<String>,
}

fn rect_points(r: Rect) -> [(f64, f64); 2] {
    [(r[0], r[1]), (r[2], r[3])]
}

fn circle_points((cx, cy): (f64, f64), r: f64) -> Vec<(f64, f64)> {
    (0..=64).map(|k| std::f64::consts::TAU * k as f64 / 64.0).map(|a| (cx + r * a.cos(), cy + r * a.sin())).collect()
}

/// Draws `pic` on `root` (`WIDTH × HEIGHT`); returns where the world landed.
pub fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, pic: &Picture) -> anyhow::Result<Frame>
where
    DB::ErrorType: 'static,
{
    plot::register_font()?;
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("drawing the maze: {e}");
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (band, rest) = root.split_vertically(TITLE_BAND);
    band.draw_text(&pic.title, &("sans-serif", 18).into_font().color(&BLACK), (MARGIN as i32, 12)).map_err(|e| err(&e))?;
    let (maze, legend) = rest.split_horizontally(MAZE_PANEL);
    let (lo, hi) = VIEW;
    let mut chart = ChartBuilder::on(&maze)
        .margin(MARGIN)
        .x_label_area_size(LABEL_AREA)
        .y_label_area_size(LABEL_AREA)
        .build_cartesian_2d(lo..hi, lo..hi)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(6)
        .y_labels(6)
        .x_desc("x")
        .y_desc("y")
        .label_style(("sans-serif", 13))
        .x_label_formatter(&|v| format!("{v:.1}"))
        .y_label_formatter(&|v| format!("{v:.1}"))
        .draw()
        .map_err(|e| err(&e))?;

    // The floor, or the heat map over it.
    match pic.heat {
        None => chart.draw_series(std::iter::once(Rectangle::new(rect_points(ARENA), FLOOR.filled()))).map_err(|e| err(&e))?,
        Some(heat) => {
            let (vmin, vmax) = heat.range();
            let cells = (0..heat.n).flat_map(|j| (0..heat.n).map(move |i| (i, j)));
            chart
                .draw_series(
                    cells.map(|(i, j)| Rectangle::new(rect_points(heat.cell(i, j)), viridis((heat.values[j * heat.n + i] - vmin) / (vmax - vmin)).filled())),
                )
                .map_err(|e| err(&e))?
        }
    };
    let walls = pic.layout.border_walls().into_iter().map(|r| Rectangle::new(rect_points(r), BORDER.filled()));
    chart.draw_series(walls).map_err(|e| err(&e))?;
    chart.draw_series(std::iter::once(Rectangle::new(rect_points(pic.layout.wall()), WALL.filled()))).map_err(|e| err(&e))?;

    // The goal with its success radius: filled on the floor, a ring over a heat map.
    let ring = circle_points(GOAL, GOAL_RADIUS);
    if pic.heat.is_none() {
        chart.draw_series(std::iter::once(Polygon::new(ring.clone(), GOAL_COLOR.mix(0.8).filled()))).map_err(|e| err(&e))?;
    }
    chart.draw_series(std::iter::once(PathElement::new(ring.clone(), GOAL_COLOR.stroke_width(4)))).map_err(|e| err(&e))?;
    chart.draw_series(std::iter::once(PathElement::new(ring, BLACK.stroke_width(1)))).map_err(|e| err(&e))?;
    // The start with its noise box.
    let n = START_NOISE;
    let start_box = [START.0 - n, START.1 - n, START.0 + n, START.1 + n];
    chart.draw_series(std::iter::once(Rectangle::new(rect_points(start_box), START_COLOR.stroke_width(2)))).map_err(|e| err(&e))?;

    // The rollouts: a line each (with a white halo over a heat map), a ring at
    // the start and a dot at the end.
    for (k, path) in pic.paths.iter().enumerate() {
        let color = path_color(k);
        if pic.heat.is_some() {
            chart.draw_series(std::iter::once(PathElement::new(path.clone(), WHITE.stroke_width(4)))).map_err(|e| err(&e))?;
        }
        chart.draw_series(std::iter::once(PathElement::new(path.clone(), color.stroke_width(2)))).map_err(|e| err(&e))?;
        if let (Some(&first), Some(&last)) = (path.first(), path.last()) {
            chart.draw_series([Circle::new(first, 4, color.stroke_width(2)), Circle::new(last, 4, color.filled())]).map_err(|e| err(&e))?;
        }
    }

    // The legend column.
    let font = ("sans-serif", 14).into_font().color(&BLACK);
    let (x0, mut y) = (12, 20);
    let swatch = |y: i32| [(x0, y), (x0 + 18, y + 14)];
    legend.draw(&Rectangle::new(swatch(y), GOAL_COLOR.filled())).map_err(|e| err(&e))?;
    legend.draw_text(&format!("goal, radius {GOAL_RADIUS}"), &font, (x0 + 26, y)).map_err(|e| err(&e))?;
    y += 26;
    legend.draw(&Rectangle::new(swatch(y), START_COLOR.stroke_width(2))).map_err(|e| err(&e))?;
    legend.draw_text(&format!("start ± {START_NOISE}"), &font, (x0 + 26, y)).map_err(|e| err(&e))?;
    y += 26;
    legend.draw(&Rectangle::new(swatch(y), WALL.filled())).map_err(|e| err(&e))?;
    legend.draw_text("inner wall", &font, (x0 + 26, y)).map_err(|e| err(&e))?;
    y += 26;
    let first = path_color(0);
    legend.draw(&PathElement::new(vec![(x0, y + 7), (x0 + 18, y + 7)], first.stroke_width(2))).map_err(|e| err(&e))?;
    legend.draw_text(&format!("{} rollouts", pic.paths.len()), &font, (x0 + 26, y)).map_err(|e| err(&e))?;
    y += 22;
    legend.draw(&Circle::new((x0 + 9, y + 7), 4, first.stroke_width(2))).map_err(|e| err(&e))?;
    legend.draw_text("first state", &font, (x0 + 26, y)).map_err(|e| err(&e))?;
    y += 22;
    legend.draw(&Circle::new((x0 + 9, y + 7), 4, first.filled())).map_err(|e| err(&e))?;
    legend.draw_text("last state", &font, (x0 + 26, y)).map_err(|e| err(&e))?;
    y += 34;
    for note in &pic.notes {
        legend.draw_text(note, &font, (x0, y)).map_err(|e| err(&e))?;
        y += 20;
    }
    if let Some(heat) = pic.heat {
        // A vertical colour bar, highest value on top.
        let (vmin, vmax) = heat.range();
        let (top, bottom) = (y + 40, (HEIGHT - TITLE_BAND - 60) as i32);
        legend.draw_text(&heat.label, &font, (x0, y + 14)).map_err(|e| err(&e))?;
        for py in top..=bottom {
            let v = (bottom - py) as f64 / (bottom - top).max(1) as f64;
            legend.draw(&Rectangle::new([(x0, py), (x0 + 24, py + 1)], viridis(v).filled())).map_err(|e| err(&e))?;
        }
        legend.draw(&Rectangle::new([(x0, top), (x0 + 24, bottom + 1)], BLACK.stroke_width(1))).map_err(|e| err(&e))?;
        for (v, py) in [(vmax, top), ((vmin + vmax) / 2.0, (top + bottom) / 2), (vmin, bottom)] {
            legend.draw_text(&format!("{v:.3}"), &font, (x0 + 32, py - 7)).map_err(|e| err(&e))?;
        }
    }

    let to = |p: (f64, f64)| chart.backend_coord(&p);
    let ((left, bottom), (right, top)) = (to((lo, lo)), to((hi, hi)));
    root.present().map_err(|e| err(&e))?;
    Ok(Frame { left, right, bottom, top })
}

/// Draws `pic` into a `WIDTH × HEIGHT` PNG at `path`.
pub fn write_png(path: &Path, pic: &Picture) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
    draw(&root, pic).map_err(|e| anyhow::anyhow!("{}: {e:#}", path.display()))?;
    Ok(())
}

/// Draws `pics` as panels of `WIDTH × HEIGHT`, `cols` to a row, into one PNG at `path`.
pub fn write_grid_png(path: &Path, pics: &[Picture], cols: usize) -> anyhow::Result<()> {
    anyhow::ensure!(!pics.is_empty() && cols > 0, "a grid needs at least one picture and one column");
    let rows = pics.len().div_ceil(cols);
    let root = BitMapBackend::new(path, (WIDTH * cols.min(pics.len()) as u32, HEIGHT * rows as u32)).into_drawing_area();
    let panels = root.split_evenly((rows, cols.min(pics.len())));
    for (panel, pic) in panels.iter().zip(pics) {
        draw(panel, pic).map_err(|e| anyhow::anyhow!("{}: {e:#}", path.display()))?;
    }
    for panel in panels.iter().skip(pics.len()) {
        panel.fill(&WHITE).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    root.present().map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array1, Array2, Array3};

    fn layout(env: &str) -> &'static Layout {
        layout_of("j-test", env).unwrap()
    }

    #[test]
    fn walls_follow_the_table_of_algorithms_md() {
        // docs/algorithms.md §9.1: anchored, ℓ, h per variant; the wall is 0.04 thick.
        let m = layout("stirl/PointMaze-v0");
        assert_eq!(m.wall(), [0.0, 0.48, 2.0 / 3.0, 0.52]);
        assert_eq!(m.gap(), (2.0 / 3.0, 1.0));
        let w = layout("stirl/PointMazeI-v0").wall();
        assert_eq!((w[1], w[3]), (1.0 / 3.0 - 0.02, 1.0 / 3.0 + 0.02));
        assert_eq!(layout("stirl/PointMazeIII-v0").wall()[2], 1.0 / 3.0);
        let iv = layout("stirl/PointMazeIV-v0");
        assert_eq!((iv.wall()[0], iv.wall()[2]), (1.0 - 2.0 / 3.0, 1.0));
        assert_eq!(iv.gap(), (0.0, 1.0 - 2.0 / 3.0));
        assert_eq!(layout("stirl/PointMazeV-v0").gap(), (0.0, 1.0 - 1.0 / 3.0));
        // The border sits just outside the unit square, which stays free.
        let [bottom, top, left, right] = m.border_walls();
        assert_eq!((bottom[3], top[1], left[2], right[0]), (0.0, 1.0, 0.0, 1.0));
        assert_eq!((bottom[0], bottom[2], bottom[1]), (-0.04, 1.04, -0.04));
        let json = layouts_json();
        assert_eq!(json.as_object().unwrap().len(), 6);
        assert_eq!(json["stirl/PointMazeV-v0"]["anchored"], "right");
        assert_eq!(json["stirl/PointMaze-v0"]["wall"][1], 0.48);
    }

    #[test]
    fn other_envs_are_refused_by_name() {
        let e = layout_of("j-1", "Hopper-v5").unwrap_err().to_string();
        assert_eq!(e, "plot-maze draws stirl/PointMaze* envs; job j-1 is on Hopper-v5");
        assert!(layout_of("j-1", "stirl/PointMazeVI-v0").is_err());
    }

    #[test]
    fn paths_run_to_absorption_and_success_is_the_last_position() {
        // Episode 0 ends at the goal; episode 1 is absorbed after 1 step, far from it.
        let obs = Array3::from_shape_vec(
            (2, 3, 4),
            vec![
                0.5, 0.1, 0.0, 0.0, 0.5, 0.5, 0.0, 0.0, 0.52, 0.75, 0.0, 0.0, //
                0.5, 0.1, 0.0, 0.0, 0.6, 0.2, 0.0, 0.0, 0.6, 0.2, 0.0, 0.0,
            ],
        )
        .unwrap();
        let data = Rollouts { obs, rews: Array2::zeros((2, 2)), lengths: Array1::from(vec![2, 1]) };
        let paths = positions(&data);
        assert_eq!(paths.len(), 2);
        assert_eq!(paths[0].len(), 3);
        assert_eq!(paths[1].len(), 2);
        assert!((paths[0][2].0 - 0.52).abs() < 1e-6 && (paths[1][1].1 - 0.2).abs() < 1e-6);
        assert_eq!(successes(&paths), 1);
        assert_eq!(successes(&[vec![(0.5 + GOAL_RADIUS * 1.01, 0.8)]]), 0);
        // Passing through the disc is not a success: only the last position counts.
        assert_eq!(successes(&[vec![(0.5, 0.8), (0.5, 0.95)]]), 0);
    }

    #[test]
    fn the_heat_grid_covers_the_arena_by_cell_centres() {
        assert_eq!(Heat::centre(4, 0, 0), (0.125, 0.125));
        assert_eq!(Heat::centre(4, 3, 1), (0.875, 0.375));
        let c = Heat::centres(4);
        assert_eq!((c.len(), c[1], c[4]), (16, (0.375, 0.125), (0.125, 0.375)));
        let h = Heat { n: 2, values: vec![1.0, f64::NAN, 3.0, 2.0], label: "r".into() };
        assert_eq!(h.range(), (1.0, 3.0));
        assert_eq!(h.cell(1, 0), [0.5, 0.0, 1.0, 0.5]);
        assert_eq!(Heat { n: 1, values: vec![2.0], label: "r".into() }.range(), (1.5, 2.5));
        assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
        assert_eq!(viridis(1.0), RGBColor(253, 231, 37));
        assert_eq!(viridis(0.5), RGBColor(33, 145, 140));
        assert_eq!(viridis(f64::NAN), viridis(-3.0));
    }

    #[test]
    fn the_frame_is_square_and_y_points_up() {
        let f = Frame::expected();
        assert_eq!(f.right - f.left, f.bottom - f.top, "{f:?}");
        assert_eq!(f.to_pixel((VIEW.0, VIEW.0)), (f.left, f.bottom));
        assert_eq!(f.to_pixel((VIEW.1, VIEW.1)), (f.right, f.top));
        let (x0, y0) = f.to_pixel((0.0, 0.0));
        let (x1, y1) = f.to_pixel((1.0, 1.0));
        assert!(x1 > x0 && y1 < y0);
        assert!(((x1 - x0) - (y0 - y1)).abs() <= 1);
        assert!(f.right <= MAZE_PANEL as i32 && f.bottom <= HEIGHT as i32);
    }

    /// Renders into memory and returns the RGB buffer and the frame.
    fn render(pic: &Picture) -> (Vec<u8>, Frame) {
        let mut buf = vec![0u8; (WIDTH * HEIGHT * 3) as usize];
        let frame = {
            let root = BitMapBackend::with_buffer(&mut buf, (WIDTH, HEIGHT)).into_drawing_area();
            draw(&root, pic).unwrap()
        };
        (buf, frame)
    }

    fn pixel(buf: &[u8], frame: &Frame, p: (f64, f64)) -> RGBColor {
        let (x, y) = frame.to_pixel(p);
        let k = ((y as u32 * WIDTH + x as u32) * 3) as usize;
        RGBColor(buf[k], buf[k + 1], buf[k + 2])
    }

    #[test]
    fn the_picture_puts_walls_goal_and_paths_where_the_geometry_says() {
        let paths = vec![vec![(0.1, 0.3), (0.9, 0.3)]];
        for env in ["stirl/PointMaze-v0", "stirl/PointMazeIV-v0"] {
            let l = layout(env);
            let pic = Picture { layout: l, title: format!("{env}: test"), paths: &paths, heat: None, notes: vec!["1/1 reach the goal".into()] };
            let (buf, frame) = render(&pic);
            assert_eq!(frame, Frame::expected(), "plotters placed the maze elsewhere than the layout constants say");
            let at = |p| pixel(&buf, &frame, p);
            let (wall_x, gap_x) = if l.anchored == Anchor::Left { (0.3, 0.85) } else { (0.7, 0.15) };
            assert_eq!(at((wall_x, 0.5)), WALL, "{env}");
            assert_eq!(at((gap_x, 0.5)), FLOOR, "{env}");
            assert_eq!(at((0.2, 0.7)), FLOOR, "{env}");
            assert_eq!(at((-0.02, 0.5)), BORDER);
            assert_eq!(at((0.5, 1.02)), BORDER);
            assert_eq!(at((-0.05, -0.05)), WHITE, "outside the border");
            let goal = at(GOAL);
            assert!(goal.0 > 240 && goal.1 > 200 && goal.2 < 80, "{goal:?}");
            assert_eq!(at((0.5, 0.3)), path_color(0), "the path");
            assert_eq!(at((START.0 - START_NOISE, START.1)), START_COLOR, "the start box's left edge");
            assert_eq!(at(START), FLOOR, "the start box is an outline");
        }
    }

    #[test]
    fn the_heat_map_colours_the_floor_by_value() {
        // r = x: dark (low) on the left, yellow (high) on the right.
        let n = 10;
        let values = Heat::centres(n).into_iter().map(|(x, _)| x).collect();
        let heat = Heat { n, values, label: "r_θ(x, y, 0, 0)".into() };
        let l = layout("stirl/PointMaze-v0");
        let pic = Picture { layout: l, title: "heat".into(), paths: &[], heat: Some(&heat), notes: vec![] };
        let (buf, frame) = render(&pic);
        assert_eq!(pixel(&buf, &frame, (0.05, 0.2)), viridis(0.0));
        assert_eq!(pixel(&buf, &frame, (0.95, 0.2)), viridis(1.0));
        assert_eq!(pixel(&buf, &frame, (0.45, 0.7)), viridis(4.0 / 9.0));
        assert_eq!(pixel(&buf, &frame, (0.3, 0.5)), WALL, "walls are drawn over the heat map");
    }

    #[test]
    fn a_png_file_has_the_picture_size() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("maze.png");
        let paths = vec![vec![(0.5, 0.1), (0.8, 0.5), (0.5, 0.9)]];
        write_png(&path, &Picture { layout: layout("stirl/PointMazeII-v0"), title: "t".into(), paths: &paths, heat: None, notes: vec![] }).unwrap();
        let b = std::fs::read(&path).unwrap();
        assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!((u32::from_be_bytes(b[16..20].try_into().unwrap()), u32::from_be_bytes(b[20..24].try_into().unwrap())), (WIDTH, HEIGHT));
    }
}
