//! Trajectory figures (PNG, SVG) and animations (GIF) in the paper's style (Figs. 6–13):
//! blue UAVs, red targets, black obstacles, fading paths, dashed polygons joining the UAVs
//! that rounded a target up, and a legend. The font is bundled (DejaVu Sans), so no system
//! font lookup happens.
//!
//! The `roundup` binary writes these files (`simulate --render`, `render`); the Python
//! bindings return [`frame_rgb`] as `render_mode="rgb_array"` frames, so both draw the same
//! picture.
#![warn(missing_docs)]

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use roundup_env::record::EpisodeRecord;
use std::path::{Path, PathBuf};
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Registers the bundled font under "sans-serif" (idempotent).
pub fn ensure_font() {
    REGISTER.call_once(|| {
        // The bytes are a valid TTF shipped with the crate; failure would be a build defect.
        let _ = register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

const UAV: RGBColor = RGBColor(31, 90, 200);
const TARGET: RGBColor = RGBColor(215, 40, 40);
const OBSTACLE: RGBColor = RGBColor(20, 20, 20);

/// Why a figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The episode record has no step to draw.
    #[error("the episode record is empty")]
    EmptyRecord,
    /// The output path is a file where a directory is needed.
    #[error("--out {0}: is a file, not a directory (the figures are written into a directory)")]
    NotADirectory(PathBuf),
    /// The output directory could not be created.
    #[error("--out {path}: {source}")]
    Io {
        /// The directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A frame size outside what is drawn.
    #[error("frame size {0}×{1}: each side must be in [64, 4096] pixels")]
    BadSize(u32, u32),
    /// plotters failed (a backend or encoder error).
    #[error("drawing failed: {0}")]
    Draw(String),
}

/// The result of this crate's functions.
pub type Result<T> = std::result::Result<T, RenderError>;

fn err<E: std::fmt::Display>(e: E) -> RenderError {
    RenderError::Draw(e.to_string())
}

/// Where a figure bound for `path` is drawn first: a hidden sibling with the same extension
/// (plotters picks the image format by it), renamed into place by [`commit_figure`]. A
/// figure is never seen half-written under its final name, also when the disk is full.
pub fn temp_figure_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(|| "figure".into(), |n| n.to_string_lossy().into_owned());
    path.with_file_name(format!(".{name}.tmp{}", std::process::id()))
        .with_extension(path.extension().unwrap_or_default())
}

/// Finishes a figure drawn to `tmp` ([`temp_figure_path`]): on `Ok`, flushes it to disk and
/// renames it to `path`; on an error, removes it. Either way `path` holds a whole figure or
/// what it held before.
pub fn commit_figure<E>(
    drawn: std::result::Result<(), E>,
    tmp: &Path,
    path: &Path,
) -> std::result::Result<(), CommitError<E>> {
    let finish = || -> std::io::Result<()> {
        std::fs::File::open(tmp)?.sync_all()?;
        std::fs::rename(tmp, path)
    };
    let outcome = match drawn {
        Err(e) => Err(CommitError::Draw(e)),
        Ok(()) => finish().map_err(|source| CommitError::Io {
            path: path.to_path_buf(),
            source,
        }),
    };
    if outcome.is_err() {
        let _ = std::fs::remove_file(tmp);
    }
    outcome
}

/// Why [`commit_figure`] failed: drawing, or writing the finished file.
#[derive(Debug, thiserror::Error)]
pub enum CommitError<E> {
    /// Drawing (or plotters' own write of the temporary file) failed.
    #[error("{0}")]
    Draw(E),
    /// The finished figure could not be flushed or renamed into place.
    #[error("writing {path}: {source}")]
    Io {
        /// The figure's final path.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

impl From<CommitError<RenderError>> for RenderError {
    fn from(e: CommitError<RenderError>) -> Self {
        match e {
            CommitError::Draw(e) => e,
            CommitError::Io { path, source } => RenderError::Io { path, source },
        }
    }
}

/// Draws frame `upto` (inclusive) of `rec` on `root`.
fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    rec: &EpisodeRecord,
    upto: usize,
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(err)?;
    let l = rec.half_width;

    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(30)
        .y_label_area_size(36)
        .build_cartesian_2d(-l..l, -l..l)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x")
        .y_desc("y")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    // Pixels per world unit, for radii.
    let plot_w = chart.plotting_area().dim_in_pixel().0 as f64;
    let px = |r: f64| ((r * plot_w / (2.0 * l)).round() as i32).max(2);
    let steps = upto.min(rec.uav.len() - 1);
    // Obstacles.
    let obst = &rec.obstacle[steps];
    chart
        .draw_series(
            obst.iter()
                .map(|o| Circle::new((o[0], o[1]), px(rec.radii[2]), OBSTACLE.filled())),
        )
        .map_err(err)?
        .label("obstacle")
        .legend(|(x, y)| Circle::new((x + 8, y), 5, OBSTACLE.filled()));
    // Fading paths: older segments lighter.
    let n = rec.uav[0].len();
    let k = rec.target[0].len();
    let fade = |t: usize| 0.15 + 0.85 * (t as f64 / steps.max(1) as f64);
    for i in 0..n {
        chart
            .draw_series((1..=steps).map(|t| {
                let a = rec.uav[t - 1][i];
                let b = rec.uav[t][i];
                PathElement::new(
                    vec![(a[0], a[1]), (b[0], b[1])],
                    UAV.mix(fade(t)).stroke_width(2),
                )
            }))
            .map_err(err)?;
    }
    for j in 0..k {
        chart
            .draw_series((1..=steps).filter(|&t| rec.active[t - 1][j]).map(|t| {
                let a = rec.target[t - 1][j];
                let b = rec.target[t][j];
                PathElement::new(
                    vec![(a[0], a[1]), (b[0], b[1])],
                    TARGET.mix(fade(t)).stroke_width(2),
                )
            }))
            .map_err(err)?;
    }
    // Dashed polygons of the UAVs that rounded each target up, at the capture step.
    for cap in rec.captures.iter().flatten() {
        let (at, who) = cap;
        if *at > steps || who.len() < 3 {
            continue;
        }
        let mut pts: Vec<(f64, f64)> = who
            .iter()
            .map(|&i| (rec.uav[*at][i][0], rec.uav[*at][i][1]))
            .collect();
        // Order the vertices by angle around their mean so the polygon does not self-cross.
        let (mx, my) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
        let (mx, my) = (mx / pts.len() as f64, my / pts.len() as f64);
        pts.sort_by(|a, b| {
            (a.1 - my)
                .atan2(a.0 - mx)
                .total_cmp(&(b.1 - my).atan2(b.0 - mx))
        });
        pts.push(pts[0]);
        chart
            .draw_series(DashedLineSeries::new(pts, 6, 4, BLACK.stroke_width(1)))
            .map_err(err)?;
    }
    // Start positions: hollow markers.
    chart
        .draw_series(
            rec.uav[0]
                .iter()
                .map(|p| Circle::new((p[0], p[1]), 4, UAV.stroke_width(1))),
        )
        .map_err(err)?;
    chart
        .draw_series(
            rec.target[0]
                .iter()
                .map(|p| Circle::new((p[0], p[1]), 4, TARGET.stroke_width(1))),
        )
        .map_err(err)?;
    // Current positions.
    chart
        .draw_series(
            rec.uav[steps]
                .iter()
                .map(|p| Circle::new((p[0], p[1]), px(rec.radii[0]), UAV.mix(0.8).filled())),
        )
        .map_err(err)?
        .label("UAV")
        .legend(|(x, y)| Circle::new((x + 8, y), 5, UAV.filled()));
    chart
        .draw_series((0..k).map(|j| {
            let p = rec.target[steps][j];
            let style = if rec.active[steps][j] {
                TARGET.filled()
            } else {
                TARGET.stroke_width(2)
            };
            Circle::new((p[0], p[1]), px(rec.radii[1]).max(4), style)
        }))
        .map_err(err)?
        .label("target (ring: rounded up)")
        .legend(|(x, y)| Circle::new((x + 8, y), 5, TARGET.filled()));
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(l + 1.0, l + 1.0)],
            BLACK,
        )))
        .map_err(err)?
        .label("roundup (dashed)")
        .legend(|(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new(vec![(0, 0), (6, 0)], BLACK.stroke_width(1))
                + PathElement::new(vec![(10, 0), (16, 0)], BLACK.stroke_width(1))
        });
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

/// The figure of `rec` up to its last recorded step, `width`×`height` pixels, as RGB bytes
/// (row-major from the top-left, 3 bytes a pixel): the picture `trajectory.png` shows, for
/// frames of a live episode (the Python bindings' `rgb_array`).
pub fn frame_rgb(rec: &EpisodeRecord, title: &str, width: u32, height: u32) -> Result<Vec<u8>> {
    if !(64..=4096).contains(&width) || !(64..=4096).contains(&height) {
        return Err(RenderError::BadSize(width, height));
    }
    if rec.uav.is_empty() {
        return Err(RenderError::EmptyRecord);
    }
    ensure_font();
    let mut buf = vec![0u8; 3 * width as usize * height as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        draw(&root, rec, rec.uav.len() - 1, title)?;
    }
    Ok(buf)
}

/// Writes `trajectory.png`, `trajectory.svg` and `episode.gif` for `rec` into `dir`.
pub fn render_episode(rec: &EpisodeRecord, dir: &Path, title: &str) -> Result<Vec<PathBuf>> {
    if rec.uav.is_empty() {
        return Err(RenderError::EmptyRecord);
    }
    ensure_font();
    if dir.exists() && !dir.is_dir() {
        return Err(RenderError::NotADirectory(dir.to_path_buf()));
    }
    std::fs::create_dir_all(dir).map_err(|source| RenderError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let last = rec.uav.len() - 1;
    let title = format!(
        "{title} · {} steps · {}",
        rec.steps(),
        if rec.success { "success" } else { "no success" }
    );
    // Each file is drawn to a temporary sibling and renamed into place when whole.
    let png = dir.join("trajectory.png");
    let tmp = temp_figure_path(&png);
    let drawn = {
        // The block drops the backend (which writes the file) before the rename.
        let root = BitMapBackend::new(&tmp, (800, 800)).into_drawing_area();
        draw(&root, rec, last, &title)
    };
    commit_figure(drawn, &tmp, &png)?;
    let svg = dir.join("trajectory.svg");
    let tmp = temp_figure_path(&svg);
    let drawn = {
        // The block drops the backend (which writes the file) before the rename.
        let root = SVGBackend::new(&tmp, (800, 800)).into_drawing_area();
        draw(&root, rec, last, &title)
    };
    commit_figure(drawn, &tmp, &svg)?;
    let gif = dir.join("episode.gif");
    let tmp = temp_figure_path(&gif);
    let drawn = (|| {
        let root = BitMapBackend::gif(&tmp, (480, 480), 80)
            .map_err(err)?
            .into_drawing_area();
        let stride = (last / 100).max(2);
        let mut t = 0;
        loop {
            draw(&root, rec, t, &format!("t = {t}"))?;
            if t == last {
                break;
            }
            t = (t + stride).min(last);
        }
        Ok(())
    })();
    commit_figure(drawn, &tmp, &gif)?;
    Ok(vec![png, svg, gif])
}

#[cfg(test)]
mod tests {
    use super::*;
    use roundup_env::registry::roundup_scenario;
    use roundup_env::scripted::{HeuristicTeam, Team};
    use roundup_env::RoundupEnv;

    fn heuristic_record(steps: usize) -> EpisodeRecord {
        let mut env = RoundupEnv::new(roundup_scenario("s2-simple-v1").unwrap()).unwrap();
        env.reset(3).unwrap();
        let mut team = HeuristicTeam::new();
        team.reset(&env);
        let mut rec = EpisodeRecord::start(&env);
        let mut a = vec![0u8; env.n_uavs()];
        for _ in 0..steps {
            team.act(&env, &mut a);
            if env.step(&a).unwrap().done() {
                break;
            }
            rec.push(&env);
        }
        rec
    }

    #[test]
    fn a_frame_has_the_requested_size_and_shows_the_paths_drawn_so_far() {
        let start = frame_rgb(&heuristic_record(0), "t", 200, 160).unwrap();
        assert_eq!(start.len(), 200 * 160 * 3);
        assert!(start.iter().any(|&b| b != 255), "bodies and axes are drawn");
        let later = frame_rgb(&heuristic_record(40), "t", 200, 160).unwrap();
        assert_ne!(start, later, "40 steps of paths change the picture");
    }

    #[test]
    fn bad_frame_sizes_and_empty_records_are_refused_with_the_allowed_range() {
        let e = frame_rgb(&heuristic_record(0), "t", 10, 200).unwrap_err();
        assert!(e.to_string().contains("[64, 4096]"), "{e}");
        let e = frame_rgb(&EpisodeRecord::default(), "t", 100, 100).unwrap_err();
        assert!(matches!(e, RenderError::EmptyRecord), "{e}");
    }
}
