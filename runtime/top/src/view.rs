//! Drawing a snapshot: the run's line and totals, the process table (sorted by the chosen column,
//! worst first), the swarm on a canvas, the last supervisor events. The same drawing serves the
//! live screen and `covey top --once` (a fixed-size buffer printed as text).

use crate::snapshot::{ProcState, ProcessRow, Snapshot, SwarmMap};
use crate::sort::{sort, SortKey};
use ratatui::backend::TestBackend;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Line as Segment};
use ratatui::widgets::{Block, Borders, Cell, Paragraph, Row, Table};
use ratatui::{Frame, Terminal};

/// How the table is shown: its sort column and direction, and how far it is scrolled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ViewState {
    pub sort: SortKey,
    pub reversed: bool,
    /// Rows scrolled past.
    pub offset: usize,
}

/// A duration in ns the way the table shows it (`850ns`, `12.5µs`, `3.20ms`, `1.25s`).
pub fn nanos(ns: u64) -> String {
    match ns {
        0..=999 => format!("{ns}ns"),
        1_000..=999_999 => format!("{:.1}µs", ns as f64 / 1e3),
        1_000_000..=999_999_999 => format!("{:.2}ms", ns as f64 / 1e6),
        _ => format!("{:.2}s", ns as f64 / 1e9),
    }
}

fn opt<T>(v: Option<T>, f: impl Fn(T) -> String) -> String {
    v.map_or_else(|| "-".to_string(), f)
}

fn state_style(s: ProcState) -> Style {
    match s {
        ProcState::Running | ProcState::Sleeping => Style::default().fg(Color::Green),
        ProcState::Starting => Style::default().fg(Color::Cyan),
        ProcState::Flagged | ProcState::Stopped => Style::default().fg(Color::Yellow),
        ProcState::Stale | ProcState::Zombie | ProcState::Exited => Style::default().fg(Color::Red),
    }
}

/// The cells of one row, in [`SortKey::ALL`]'s order.
pub fn cells(p: &ProcessRow) -> [String; 14] {
    [
        p.name.clone(),
        opt(p.pid, |v| v.to_string()),
        p.incarnation.to_string(),
        p.state.label().to_string(),
        p.steps.to_string(),
        opt(p.rate_hz, |r| format!("{r:.1}")),
        p.deadline_misses.to_string(),
        opt(p.lateness_p99_ns, nanos),
        opt(p.data_age_p50_ns, nanos),
        opt(p.neighbours, |v| v.to_string()),
        p.samples_lost.to_string(),
        opt(p.rss_kb, |kb| format!("{:.1}", kb as f64 / 1024.0)),
        opt(p.descriptors, |v| v.to_string()),
        p.restarts.to_string(),
    ]
}

/// Room for each column's values and its heading with the sort mark.
const WIDTHS: [u16; 14] = [11, 8, 4, 9, 8, 7, 7, 9, 9, 5, 6, 7, 5, 9];

fn header(snap: &Snapshot, view: &ViewState) -> Paragraph<'static> {
    let r = &snap.run;
    let t = &snap.totals;
    let clock = match r.elapsed_s {
        Some(e) => format!("t {e:.1} s of {:.1} s", r.planned_s),
        None => "not started".to_string(),
    };
    let status = if r.live {
        Span::styled("live", Style::default().fg(Color::Green))
    } else {
        Span::styled("ended", Style::default().fg(Color::Red))
    };
    let graph = match (t.graph_sequence, t.graph_members, t.graph_edges) {
        (Some(seq), Some(members), Some(edges)) => format!("graph #{seq}: {members} robots, {edges} edges"),
        _ => "no graph".to_string(),
    };
    let lines = vec![
        Line::from(vec![
            Span::styled("covey top ", Style::default().add_modifier(Modifier::BOLD)),
            Span::raw(format!("{} ({}, {} Hz, {} robots) ", r.folder, r.mode, r.rate_hz, r.robots)),
            status,
            Span::raw(format!("  {clock}  prefix {}", r.prefix)),
        ]),
        Line::from(format!(
            "processes {} ({} up)  steps {}  misses {}  lost {}  restarts {}  rss {:.1} MB  {graph}",
            t.processes,
            t.up,
            t.steps,
            t.deadline_misses,
            t.samples_lost,
            t.restarts,
            t.rss_kb as f64 / 1024.0
        )),
        Line::from(format!(
            "sorted by {}{}  (←/→ column, r reverse, ↑/↓ scroll, q quit)",
            view.sort.heading(),
            if view.reversed { ", best first" } else { ", worst first" }
        )),
    ];
    Paragraph::new(lines)
}

fn table(snap: &Snapshot, view: &ViewState, height: u16) -> Table<'static> {
    let mut rows = snap.processes.clone();
    sort(&mut rows, view.sort, view.reversed);
    let visible = usize::from(height.saturating_sub(3)).max(1);
    let offset = view.offset.min(rows.len().saturating_sub(visible));
    let heading = Row::new(SortKey::ALL.iter().map(|&k| {
        let arrow = if k != view.sort {
            ""
        } else if view.reversed {
            "▲"
        } else {
            "▼"
        };
        let style =
            if k == view.sort { Style::default().add_modifier(Modifier::REVERSED) } else { Style::default() };
        Cell::from(format!("{}{arrow}", k.heading())).style(style)
    }))
    .style(Style::default().add_modifier(Modifier::BOLD));
    let body = rows.iter().skip(offset).take(visible).map(|p| {
        let style = state_style(p.state);
        Row::new(cells(p).into_iter().enumerate().map(|(i, c)| {
            if SortKey::ALL[i] == SortKey::State {
                Cell::from(c).style(style)
            } else {
                Cell::from(c)
            }
        }))
    });
    let title =
        format!(" processes {}-{} of {} ", offset + 1, (offset + visible).min(rows.len()), rows.len());
    Table::new(body, WIDTHS.map(Constraint::Length))
        .header(heading)
        .column_spacing(1)
        .block(Block::default().borders(Borders::ALL).title(title))
}

/// The canvas's bounds: Q's bounding box (or the robots', without a region) with a margin.
fn bounds(map: &SwarmMap) -> ([f64; 2], [f64; 2]) {
    let points: Vec<[f64; 2]> = if map.region.is_empty() {
        map.robots.iter().map(|r| [r.x, r.y]).collect()
    } else {
        map.region.clone()
    };
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for p in &points {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    if points.is_empty() {
        return ([0.0, 1.0], [0.0, 1.0]);
    }
    let pad = |k: usize| ((hi[k] - lo[k]) * 0.02).max(1e-6);
    ([lo[0] - pad(0), hi[0] + pad(0)], [lo[1] - pad(1), hi[1] + pad(1)])
}

/// The swarm map: Q's outline, the graph's edges, each robot as `●` (in the graph), `○` (up,
/// not in the graph) or `×` (down).
pub fn map_widget(map: &SwarmMap) -> Canvas<'_, impl Fn(&mut ratatui::widgets::canvas::Context<'_>) + '_> {
    let (xb, yb) = bounds(map);
    let title = format!(" swarm: {} robots, {} edges ", map.robots.len(), map.edges.len());
    Canvas::default()
        .block(Block::default().borders(Borders::ALL).title(title))
        .marker(Marker::Braille)
        .x_bounds(xb)
        .y_bounds(yb)
        .paint(move |ctx| {
            let n = map.region.len();
            for i in 0..n {
                let (a, b) = (map.region[i], map.region[(i + 1) % n]);
                ctx.draw(&Segment { x1: a[0], y1: a[1], x2: b[0], y2: b[1], color: Color::Gray });
            }
            let at = |id: u32| map.robots.iter().find(|r| r.id == id);
            for [i, j] in &map.edges {
                if let (Some(a), Some(b)) = (at(*i), at(*j)) {
                    ctx.draw(&Segment { x1: a.x, y1: a.y, x2: b.x, y2: b.y, color: Color::DarkGray });
                }
            }
            ctx.layer();
            for r in &map.robots {
                let (symbol, color) = match (r.up, r.in_graph) {
                    (true, true) => ("●", Color::Green),
                    (true, false) => ("○", Color::Yellow),
                    (false, _) => ("×", Color::Red),
                };
                ctx.print(r.x, r.y, Span::styled(symbol, Style::default().fg(color)));
            }
        })
}

fn events(snap: &Snapshot) -> Paragraph<'_> {
    let lines: Vec<Line> = snap
        .events
        .iter()
        .rev()
        .map(|e| {
            let at = opt(e.at_ms, |ms| format!("{:+.3}s", ms as f64 / 1e3));
            let detail = if e.detail.is_empty() { String::new() } else { format!(": {}", e.detail) };
            Line::from(format!(
                "{at} {} {} (pid {}, inc {}){detail}",
                e.kind, e.process, e.pid, e.incarnation
            ))
        })
        .collect();
    let lines = if lines.is_empty() { vec![Line::from("none")] } else { lines };
    Paragraph::new(lines)
        .block(Block::default().borders(Borders::ALL).title(" supervisor events, newest first "))
}

/// Draws `snap` into `frame`.
pub fn draw(frame: &mut Frame<'_>, snap: &Snapshot, view: &ViewState) {
    let area = frame.area();
    let [top, middle, bottom] =
        Layout::vertical([Constraint::Length(3), Constraint::Fill(1), Constraint::Percentage(45)])
            .areas(area);
    frame.render_widget(header(snap, view), top);
    frame.render_widget(table(snap, view, middle.height), middle);
    // The map about square on screen (a cell is about twice as high as wide).
    let map_width = (bottom.height * 2).min(bottom.width * 3 / 5);
    let [left, right] =
        Layout::horizontal([Constraint::Length(map_width), Constraint::Fill(1)]).areas(bottom);
    frame.render_widget(map_widget(&snap.map), left);
    frame.render_widget(events(snap), right);
}

/// `snap` drawn on a `width` x `height` screen, as text (trailing blanks trimmed).
pub fn text(snap: &Snapshot, view: &ViewState, width: u16, height: u16) -> String {
    let mut terminal = Terminal::new(TestBackend::new(width, height)).expect("a test backend never fails");
    terminal.draw(|f| draw(f, snap, view)).expect("a test backend never fails");
    buffer_text(terminal.backend().buffer(), Rect::new(0, 0, width, height))
}

/// The text of `area` of a buffer, one line per row, trailing blanks trimmed.
pub fn buffer_text(buffer: &ratatui::buffer::Buffer, area: Rect) -> String {
    let mut out = String::new();
    for y in area.top()..area.bottom() {
        let line: String = (area.left()..area.right()).map(|x| buffer[(x, y)].symbol()).collect();
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}
