//! `covey replay FILE --frame T --png OUT`: the recorded scene at time T, drawn top-down.
//!
//! An independent reader of `/covey/scene`: it reads the `foxglove.SceneUpdate` messages up to T
//! from the file (through the chunk index), accumulates them as Foxglove does ([`SceneState`])
//! and draws what they hold — every line (strip, loop, list; its pose, thickness, colour or
//! per-vertex colours, indices) and every sphere (its pose, size and colour), seen from above —
//! with nothing taken from the states, the graph or the scenario. Lines are drawn first, then
//! the spheres, lowest top first, as a camera above the plane z = 0 sees them. Primitives it does
//! not draw (arrows, cubes, cylinders, triangles, texts, models) are counted in the report.

use super::recording::{read_summary, Recording};
use super::scene::{Color as SceneColor, SceneEntity, SceneState, SceneUpdate, LINE_LIST, LINE_LOOP};
use super::ReplayError;
use crate::plot::{ensure_font, FONT};
use mcap::sans_io::indexed_reader::{IndexedReadEvent, IndexedReader, IndexedReaderOptions};
use plotters::prelude::*;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::PathBuf;

/// The scene's channel, its schema and encoding (docs/RECORDING.md).
pub const SCENE_TOPIC: &str = "/covey/scene";
pub const SCENE_SCHEMA: &str = "foxglove.SceneUpdate";

/// Which moment of the recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FrameTime {
    /// Seconds after the recording's first message.
    Seconds(f64),
    /// The recording's last message.
    End,
}

impl std::str::FromStr for FrameTime {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "end" {
            return Ok(FrameTime::End);
        }
        match s.parse::<f64>() {
            Ok(t) if t.is_finite() && t >= 0.0 => Ok(FrameTime::Seconds(t)),
            _ => {
                Err(format!("`{s}` is not a time: seconds after the recording's start (0 or more), or `end`"))
            }
        }
    }
}

/// What to draw and where.
#[derive(Clone, Debug)]
pub struct FrameRequest {
    pub at: FrameTime,
    pub png: PathBuf,
    /// Width and height, pixels.
    pub size: (u32, u32),
}

/// The world-to-pixel map of a frame: pixel `(col, row)` = `((x - x0) s, (y1 - y) s)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    pub x0: f64,
    pub y1: f64,
    /// Pixels per unit of the scene's frame.
    pub scale: f64,
}

impl View {
    /// The point's place on the picture, in (fractional) pixels.
    pub fn at(&self, (x, y): (f64, f64)) -> (f64, f64) {
        ((x - self.x0) * self.scale, (self.y1 - y) * self.scale)
    }
    pub fn pixel(&self, p: (f64, f64)) -> (i32, i32) {
        let (c, r) = self.at(p);
        (c.round() as i32, r.round() as i32)
    }
}

/// The four corners of a segment `half` pixels to either side of it (a quad, so that its width
/// is the same whatever its direction).
fn band(a: (f64, f64), b: (f64, f64), half: f64) -> Vec<(i32, i32)> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = (dx * dx + dy * dy).sqrt();
    let (nx, ny) = if len > 0.0 { (-dy / len * half, dx / len * half) } else { (half, 0.0) };
    let px = |(x, y): (f64, f64)| (x.round() as i32, y.round() as i32);
    vec![
        px((a.0 + nx, a.1 + ny)),
        px((b.0 + nx, b.1 + ny)),
        px((b.0 - nx, b.1 - ny)),
        px((a.0 - nx, a.1 - ny)),
    ]
}

/// What a frame drew.
#[derive(Clone, Debug)]
pub struct FrameReport {
    /// The requested time and the recording's length, seconds after its first message.
    pub t_s: f64,
    pub span_s: f64,
    /// The log time of the newest scene message applied, seconds after the first message.
    pub scene_s: f64,
    pub updates: u64,
    pub entities: usize,
    pub lines: usize,
    pub spheres: usize,
    /// Primitives held but not drawn, by kind.
    pub not_drawn: Vec<(&'static str, usize)>,
    pub frames: Vec<String>,
    pub view: View,
}

fn bad(rec: &Recording, why: String) -> ReplayError {
    ReplayError::Frame { path: rec.path.display().to_string(), why }
}

/// The scene as it stands at `req.at`, drawn into `req.png`.
///
/// # Errors
/// The file has no scene channel, the time is past its end or before its first scene, a scene
/// message is not a SceneUpdate, there is nothing to draw, or the PNG cannot be written.
pub fn render_frame(rec: &Recording, req: &FrameRequest) -> Result<FrameReport, ReplayError> {
    let (first, last) = rec.span_ns.ok_or_else(|| bad(rec, "has no message statistics".into()))?;
    let span_s = last.saturating_sub(first) as f64 * 1e-9;
    let t_s = match req.at {
        FrameTime::End => span_s,
        FrameTime::Seconds(t) if t <= span_s => t,
        FrameTime::Seconds(t) => {
            return Err(bad(rec, format!("is {span_s:.3} s long: --frame {t} is past its end")));
        }
    };
    let at_ns = first.saturating_add((t_s * 1e9).round() as u64).min(last);
    let (state, scene_ns) = scene_at(rec, at_ns)?;
    let scene_s = scene_ns.saturating_sub(first) as f64 * 1e-9;
    let visible = state.visible_at(at_ns);
    let report = draw(rec, req, &visible)?;
    let mut frames: Vec<String> = visible.iter().map(|e| e.frame_id.clone()).collect();
    frames.sort();
    frames.dedup();
    let mut not_drawn: Vec<(&'static str, usize)> = Vec::new();
    for e in &visible {
        for (kind, n) in e.not_drawn().into_iter().filter(|(_, n)| *n > 0) {
            match not_drawn.iter_mut().find(|(k, _)| *k == kind) {
                Some(entry) => entry.1 += n,
                None => not_drawn.push((kind, n)),
            }
        }
    }
    Ok(FrameReport {
        t_s,
        span_s,
        scene_s,
        updates: state.updates,
        entities: visible.len(),
        lines: visible.iter().map(|e| e.lines.len()).sum(),
        spheres: visible.iter().map(|e| e.spheres.len()).sum(),
        not_drawn,
        frames,
        view: report,
    })
}

/// Every scene message logged at or before `at_ns`, applied in log-time order; and the newest
/// one's log time.
fn scene_at(rec: &Recording, at_ns: u64) -> Result<(SceneState, u64), ReplayError> {
    let p = rec.path.display().to_string();
    let io = |e: std::io::Error| ReplayError::Read { path: p.clone(), why: e.to_string() };
    let mcap_err = |e: mcap::McapError| ReplayError::BadMcap { path: p.clone(), why: e.to_string() };
    let mut file = File::open(&rec.path).map_err(io)?;
    let summary =
        read_summary(&mut file).map_err(mcap_err)?.ok_or(ReplayError::NoSummary { path: p.clone() })?;
    let Some(ch) = summary.channels.values().find(|c| c.topic == SCENE_TOPIC) else {
        return Err(bad(rec, format!("has no {SCENE_TOPIC} channel (a recording made without a scene)")));
    };
    let schema = ch.schema.as_ref().map_or("", |s| s.name.as_str());
    if schema != SCENE_SCHEMA || ch.message_encoding != "json" {
        return Err(bad(
            rec,
            format!(
                "has {SCENE_TOPIC} with schema `{schema}` ({}), not {SCENE_SCHEMA} (json)",
                ch.message_encoding
            ),
        ));
    }
    let opts = IndexedReaderOptions::new().include_topics([SCENE_TOPIC]).ending_at(at_ns);
    let mut reader = IndexedReader::new_with_options(&summary, opts).map_err(mcap_err)?;
    let mut state = SceneState::default();
    let mut newest = None;
    let mut chunk = Vec::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(mcap_err)? {
            IndexedReadEvent::ReadChunkRequest { offset, length } => {
                file.seek(SeekFrom::Start(offset)).map_err(io)?;
                chunk.resize(length, 0);
                file.read_exact(&mut chunk).map_err(io)?;
                reader.insert_chunk_record_data(offset, &chunk).map_err(mcap_err)?;
            }
            IndexedReadEvent::Message { header, data } => {
                let update: SceneUpdate = serde_json::from_slice(data).map_err(|e| {
                    bad(
                        rec,
                        format!(
                            "has a message {} on {SCENE_TOPIC} that is not a SceneUpdate: {e}",
                            header.sequence
                        ),
                    )
                })?;
                state.apply(update);
                newest = Some(header.log_time);
            }
        }
    }
    let first = rec.span_ns.map_or(0, |s| s.0);
    let t = at_ns.saturating_sub(first) as f64 * 1e-9;
    let newest = newest.ok_or_else(|| bad(rec, format!("has no scene at or before {t:.3} s")))?;
    Ok((state, newest))
}

fn rgba(c: SceneColor) -> RGBAColor {
    let u = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    RGBAColor(u(c.r), u(c.g), u(c.b), c.a.clamp(0.0, 1.0))
}

/// A sphere seen from above: the ellipse of its x and y sizes, turned by its pose.
fn outline(s: &super::scene::SpherePrimitive) -> Vec<(f64, f64)> {
    (0..48)
        .map(|k| {
            let a = std::f64::consts::TAU * f64::from(k) / 48.0;
            let p =
                super::scene::Vector3 { x: 0.5 * s.size.x * a.cos(), y: 0.5 * s.size.y * a.sin(), z: 0.0 };
            s.pose.apply(p)
        })
        .collect()
}

/// The view that shows every point, padded by 4% of the larger side, centred in `size`.
fn fit(points: impl Iterator<Item = (f64, f64)>, size: (u32, u32)) -> Option<View> {
    let (mut lo, mut hi) = ((f64::INFINITY, f64::INFINITY), (f64::NEG_INFINITY, f64::NEG_INFINITY));
    for (x, y) in points.filter(|(x, y)| x.is_finite() && y.is_finite()) {
        lo = (lo.0.min(x), lo.1.min(y));
        hi = (hi.0.max(x), hi.1.max(y));
    }
    if lo.0 > hi.0 {
        return None;
    }
    let side = (hi.0 - lo.0).max(hi.1 - lo.1);
    let side = if side > 0.0 { side } else { 1.0 };
    let (w, h) = (f64::from(size.0), f64::from(size.1));
    let scale = (w / (hi.0 - lo.0 + 0.08 * side)).min(h / (hi.1 - lo.1 + 0.08 * side));
    let (cx, cy) = (0.5 * (lo.0 + hi.0), 0.5 * (lo.1 + hi.1));
    Some(View { x0: cx - 0.5 * w / scale, y1: cy + 0.5 * h / scale, scale })
}

fn draw(rec: &Recording, req: &FrameRequest, visible: &[&SceneEntity]) -> Result<View, ReplayError> {
    let png = &req.png;
    if png.extension().and_then(|e| e.to_str()) != Some("png") {
        return Err(bad(
            rec,
            format!("cannot be drawn into {}: a frame is a PNG, its name must end in .png", png.display()),
        ));
    }
    let lines: Vec<_> = visible.iter().flat_map(|e| &e.lines).collect();
    let mut spheres: Vec<_> = visible.iter().flat_map(|e| &e.spheres).collect();
    // Lowest top first, so the one whose top is highest is drawn last (seen from above).
    spheres.sort_by(|a, b| {
        (a.pose.position.z + 0.5 * a.size.z).total_cmp(&(b.pose.position.z + 0.5 * b.size.z))
    });
    let outlines: Vec<Vec<(f64, f64)>> = spheres.iter().map(|s| outline(s)).collect();
    let vertices: Vec<_> = lines.iter().map(|l| l.vertices()).collect();
    let all = vertices.iter().flatten().map(|(p, _)| *p).chain(outlines.iter().flatten().copied());
    let view =
        fit(all, req.size).ok_or_else(|| bad(rec, "has a scene with nothing to draw at that time".into()))?;
    let fail = |e: String| ReplayError::Replay { what: format!("draw {}", png.display()), why: e };
    ensure_font(png).map_err(|e| fail(e.to_string()))?;
    let root = BitMapBackend::new(png, req.size).into_drawing_area();
    let go = || -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        root.fill(&WHITE)?;
        for (l, v) in lines.iter().zip(&vertices) {
            let px = if l.scale_invariant { l.thickness } else { l.thickness * view.scale };
            let half = 0.5 * px.max(1.0);
            let segments = l.segments(v.len());
            for &(a, b) in &segments {
                let band = band(view.at(v[a].0), view.at(v[b].0), half);
                root.draw(&Polygon::new(band, rgba(v[a].1).filled()))?;
            }
            // Round joins where two segments of a strip or loop meet.
            if l.kind != LINE_LIST && half >= 1.5 {
                for &(_, b) in segments.iter().filter(|(_, b)| *b != v.len() - 1 || l.kind == LINE_LOOP) {
                    let (c, r) = (view.pixel(v[b].0), half.round() as i32);
                    root.draw(&Circle::new(c, r, rgba(v[b].1).filled()))?;
                }
            }
        }
        for (s, o) in spheres.iter().zip(&outlines) {
            root.draw(&Polygon::new(
                o.iter().map(|&p| view.pixel(p)).collect::<Vec<_>>(),
                rgba(s.color).filled(),
            ))?;
        }
        let caption = format!(
            "{} at {:.2} s",
            rec.path.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned()),
            match req.at {
                FrameTime::End => rec.span_ns.map_or(0.0, |(a, b)| b.saturating_sub(a) as f64 * 1e-9),
                FrameTime::Seconds(t) => t,
            }
        );
        let h = i32::try_from(req.size.1).unwrap_or(i32::MAX);
        root.draw(&Text::new(caption, (6, h - 18), (FONT, 13).into_font().color(&RGBColor(90, 90, 90))))?;
        root.present()?;
        Ok(())
    };
    go().map_err(|e| fail(e.to_string()))?;
    Ok(view)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_parse_or_are_refused() {
        assert_eq!("end".parse::<FrameTime>(), Ok(FrameTime::End));
        assert_eq!("1.5".parse::<FrameTime>(), Ok(FrameTime::Seconds(1.5)));
        for bad in ["-1", "nan", "inf", "soon"] {
            assert!(bad.parse::<FrameTime>().unwrap_err().contains("is not a time"), "{bad}");
        }
    }

    #[test]
    fn the_view_fits_every_point_with_equal_scales() {
        let v = fit([(0.0, 0.0), (1.0, 0.5)].into_iter(), (200, 100)).unwrap();
        let (a, b) = (v.pixel((0.0, 0.0)), v.pixel((1.0, 0.5)));
        assert!(a.0 > 0 && b.0 < 200 && b.1 > 0 && a.1 < 100, "{a:?} {b:?}");
        assert_eq!(a.0, 200 - b.0, "centred");
        assert!(((b.0 - a.0) as f64 / (a.1 - b.1) as f64 - 2.0).abs() < 0.05, "same scale both ways");
        assert!(fit(std::iter::empty(), (10, 10)).is_none());
    }
}
