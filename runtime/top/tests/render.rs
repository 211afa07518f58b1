//! The screen drawn by ratatui's TestBackend from known snapshots: specific cells and columns,
//! not whole-screen dumps.

mod common;

use covey_top::snapshot::{MapRobot, SwarmMap};
use covey_top::sort::SortKey;
use covey_top::view::{buffer_text, map_widget, text, ViewState};
use ratatui::backend::TestBackend;
use ratatui::layout::Rect;
use ratatui::Terminal;

/// The screen's lines as characters (every cell one column wide here).
fn screen(view: &ViewState) -> Vec<Vec<char>> {
    text(&common::snapshot(), view, 120, 40).lines().map(|l| l.chars().collect()).collect()
}

fn find(lines: &[Vec<char>], needle: &str) -> usize {
    lines
        .iter()
        .position(|l| l.iter().collect::<String>().contains(needle))
        .unwrap_or_else(|| panic!("no line holds {needle}"))
}

/// The text of row `row` under the column headed `heading` (up to the next blank).
fn cell(lines: &[Vec<char>], heading_row: usize, heading: &str, row: usize) -> String {
    let head: String = lines[heading_row].iter().collect();
    let byte = head.find(heading).unwrap_or_else(|| panic!("no column {heading} in {head}"));
    let col = head[..byte].chars().count();
    lines[row][col..].iter().take_while(|c| **c != ' ').collect()
}

fn first_row_named(lines: &[Vec<char>], name: &str) -> usize {
    lines
        .iter()
        .position(|l| l.iter().collect::<String>().starts_with(&format!("│{name} ")))
        .unwrap_or_else(|| panic!("no row {name}"))
}

#[test]
fn the_table_shows_each_process_worst_first_under_its_columns() {
    let lines = screen(&ViewState::default());
    let head = find(&lines, "│process");
    let heading: String = lines[head].iter().collect();
    assert!(heading.contains("state▼"), "the sort column is marked: {heading}");
    // Worst first: the hung robot, then the one without a beat, then the restarted one.
    assert_eq!(cell(&lines, head, "process", head + 1), "│robot-2".trim_start_matches('│'));
    assert_eq!(cell(&lines, head, "state", head + 1), "stale");
    assert_eq!(cell(&lines, head, "process", head + 2), "robot-3");
    assert_eq!(cell(&lines, head, "pid", head + 2), "-");
    assert_eq!(cell(&lines, head, "state", head + 2), "starting");
    let r1 = first_row_named(&lines, "robot-1");
    assert_eq!(r1, head + 3);
    for (column, want) in [
        ("pid", "201"),
        ("inc", "1"),
        ("state", "sleeping"),
        ("steps", "120"),
        ("rate/s", "49.0"),
        ("late p99", "4.00ms"),
        ("age p50", "8.00ms"),
        ("nbrs", "2"),
        ("rss MB", "14.6"),
        ("fds", "40"),
        ("restarts", "1"),
    ] {
        assert_eq!(cell(&lines, head, column, r1), want, "robot-1's {column}");
    }
    let r0 = first_row_named(&lines, "robot-0");
    assert_eq!((cell(&lines, head, "misses", r0), cell(&lines, head, "lost", r0)), ("2".into(), "1".into()));
    assert_eq!(cell(&lines, head, "late p99", r0), "1.50ms");
    assert_eq!(cell(&lines, head, "late p99", first_row_named(&lines, "oracle")), "-");
}

#[test]
fn another_sort_column_reorders_the_rows_and_moves_the_mark() {
    let view = ViewState { sort: SortKey::Misses, ..Default::default() };
    let lines = screen(&view);
    let head = find(&lines, "│process");
    let heading: String = lines[head].iter().collect();
    assert!(heading.contains("misses▼") && !heading.contains("state▼"), "{heading}");
    assert_eq!(cell(&lines, head, "process", head + 1), "robot-2");
    assert_eq!(cell(&lines, head, "process", head + 2), "robot-0");
    let reversed = screen(&ViewState { reversed: true, ..view });
    let head = find(&reversed, "│process");
    assert!(reversed[head].iter().collect::<String>().contains("misses▲"));
    assert_eq!(
        cell(&reversed, head, "process", head + 1),
        "robot-3",
        "fewest misses first, last in process order"
    );
    // Everything fits on 40 lines: no scrolling. On 20 (five rows shown) one row can be scrolled past.
    let all_fit = screen(&ViewState { offset: 2, ..view });
    assert_eq!(
        cell(&all_fit, find(&all_fit, "│process"), "process", find(&all_fit, "│process") + 1),
        "robot-2"
    );
    let small = |offset| -> Vec<Vec<char>> {
        let v = ViewState { offset, ..view };
        text(&common::snapshot(), &v, 120, 20).lines().map(|l| l.chars().collect()).collect()
    };
    for offset in [1, 5] {
        let lines = small(offset);
        let head = find(&lines, "│process");
        assert_eq!(cell(&lines, head, "process", head + 1), "robot-0", "scrolled by {offset}");
        assert!(lines[head - 1].iter().collect::<String>().contains("processes 2-6 of 6"));
    }
}

#[test]
fn the_header_and_the_events_show_the_totals_and_the_restart() {
    let lines = screen(&ViewState::default());
    let all: Vec<String> = lines.iter().map(|l| l.iter().collect()).collect();
    assert!(all[0].starts_with("covey top covey-out/fixed (realtime, 50 Hz, 4 robots) live"), "{}", all[0]);
    assert!(all[0].contains("t 10.0 s of 30.0 s"), "{}", all[0]);
    assert!(all[1].starts_with("processes 6 (5 up)  steps 920  misses 9  lost 1  restarts 1"), "{}", all[1]);
    assert!(all[1].contains("graph #77: 3 robots, 3 edges"), "{}", all[1]);
    let restart = find(&lines, "restart robot-1 (pid 201, inc 1): incarnation 1");
    let exit = find(&lines, "exit robot-1 (pid 104, inc 0): ended by signal 9");
    assert!(restart < exit, "newest first");
    assert!(all[restart].contains("+4.500s"), "{}", all[restart]);
}

fn is_braille(c: char) -> bool {
    ('\u{2801}'..='\u{28ff}').contains(&c)
}

/// The map alone on a 24 x 14 screen (inside its border: 22 x 12 cells).
fn draw_map(map: &SwarmMap) -> Vec<Vec<char>> {
    let mut terminal = Terminal::new(TestBackend::new(24, 14)).unwrap();
    terminal.draw(|f| f.render_widget(map_widget(map), f.area())).unwrap();
    let text = buffer_text(terminal.backend().buffer(), Rect::new(0, 0, 24, 14));
    text.lines().map(|l| format!("{l:24}").chars().collect()).collect()
}

/// The cell a point is printed in: ratatui's canvas scales the bounds (Q's box padded by 2%)
/// onto the inner cells.
fn cell_of(x: f64, y: f64) -> (usize, usize) {
    let (lo, hi) = (-0.02, 1.02);
    let col = ((x - lo) * 21.0 / (hi - lo)) as usize + 1;
    let row = ((hi - y) * 11.0 / (hi - lo)) as usize + 1;
    (col, row)
}

fn square_map(edges: Vec<[u32; 2]>) -> SwarmMap {
    let robot = |id, x, y, up, in_graph| MapRobot { id, x, y, up, in_graph };
    SwarmMap {
        region: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
        robots: vec![
            robot(0, 0.5, 0.5, true, true),
            robot(1, 0.9, 0.1, true, false),
            robot(2, 0.1, 0.9, false, false),
        ],
        edges,
    }
}

#[test]
fn the_map_puts_each_robot_in_its_cell_with_its_mark() {
    let screen = draw_map(&square_map(vec![[0, 1]]));
    let at = |(c, r): (usize, usize)| screen[r][c];
    assert_eq!(at(cell_of(0.5, 0.5)), '●', "in the graph");
    assert_eq!(at(cell_of(0.9, 0.1)), '○', "up, not in the graph");
    assert_eq!(at(cell_of(0.1, 0.9)), '×', "down");
    // Q's outline runs along the inside of the border.
    assert!(is_braille(screen[1][1]) && is_braille(screen[12][22]), "{:?}", screen[1]);
    let title: String = screen[0].iter().collect();
    assert!(title.contains("swarm: 3 robots"), "{title}");
}

#[test]
fn the_map_draws_the_graphs_edges_and_nothing_where_there_is_none() {
    let near = |screen: &[Vec<char>], (c, r): (usize, usize)| {
        (r - 1..=r + 1).any(|row| (c - 1..=c + 1).any(|col| is_braille(screen[row][col])))
    };
    // Halfway between robots 0 and 1.
    let middle = cell_of(0.7, 0.3);
    let with = draw_map(&square_map(vec![[0, 1]]));
    assert!(near(&with, middle), "the edge 0-1 is drawn");
    let without = draw_map(&square_map(vec![]));
    assert!(!near(&without, middle), "no edge, nothing drawn");
    // An edge to a robot the map does not have is left out rather than drawn to nowhere.
    let dangling = draw_map(&square_map(vec![[0, 9]]));
    assert_eq!(
        dangling,
        without
            .iter()
            .enumerate()
            .map(|(i, l)| if i == 0 { dangling[0].clone() } else { l.clone() })
            .collect::<Vec<_>>()
    );
}
