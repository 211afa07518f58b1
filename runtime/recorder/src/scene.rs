//! The swarm as a `foxglove.SceneUpdate` (JSON), top-down in the plane z = 0 of frame `covey`:
//! Q's outline, every robot's Voronoi cell (covey-core's `CellBuilder`, from the graph and the
//! positions), the Delaunay edges, the robots and the Gaussian centres. A pure function of the
//! positions, the graph and the region.

use covey_core::geometry::{CellBuilder, Neighbour};
use covey_core::{Point, Region};
use covey_wire::GraphSample;
use serde::Serialize;

/// A time as foxglove writes it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Time {
    pub sec: u64,
    pub nsec: u32,
}

impl Time {
    pub fn from_ns(ns: u64) -> Time {
        Time { sec: ns / 1_000_000_000, nsec: (ns % 1_000_000_000) as u32 }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LinePrimitive {
    /// 0 strip, 1 loop, 2 list.
    #[serde(rename = "type")]
    pub kind: u8,
    pub pose: Pose,
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<Vector3>,
    pub color: Color,
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SpherePrimitive {
    pub pose: Pose,
    pub size: Vector3,
    pub color: Color,
}

/// An empty list of a primitive kind the scene does not use.
type Unused = Vec<serde_json::Value>;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: String,
    pub id: String,
    pub lifetime: Time,
    pub frame_locked: bool,
    pub metadata: Vec<KeyValue>,
    pub arrows: Unused,
    pub cubes: Unused,
    pub spheres: Vec<SpherePrimitive>,
    pub cylinders: Unused,
    pub lines: Vec<LinePrimitive>,
    pub triangles: Unused,
    pub texts: Unused,
    pub models: Unused,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneUpdate {
    pub deletions: Unused,
    pub entities: Vec<SceneEntity>,
}

/// The frame every entity is drawn in.
pub const FRAME: &str = "covey";

const IDENTITY: Quaternion = Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };
const ORIGIN: Pose = Pose { position: Vector3 { x: 0.0, y: 0.0, z: 0.0 }, orientation: IDENTITY };
const OUTLINE: Color = Color { r: 0.1, g: 0.1, b: 0.1, a: 1.0 };
const CELL: Color = Color { r: 0.2, g: 0.45, b: 0.85, a: 0.9 };
const EDGE: Color = Color { r: 0.6, g: 0.6, b: 0.6, a: 0.8 };
const ROBOT: Color = Color { r: 0.85, g: 0.25, b: 0.15, a: 1.0 };
const OUTSIDE: Color = Color { r: 0.55, g: 0.55, b: 0.55, a: 1.0 };
const CENTRE: Color = Color { r: 0.15, g: 0.65, b: 0.3, a: 0.8 };

fn at(p: Point) -> Vector3 {
    Vector3 { x: p.x, y: p.y, z: 0.0 }
}

fn entity(id: &str, time: Time, lines: Vec<LinePrimitive>, spheres: Vec<SpherePrimitive>) -> SceneEntity {
    SceneEntity {
        timestamp: time,
        frame_id: FRAME.to_string(),
        id: id.to_string(),
        lifetime: Time::default(),
        frame_locked: false,
        metadata: Vec::new(),
        arrows: Vec::new(),
        cubes: Vec::new(),
        spheres,
        cylinders: Vec::new(),
        lines,
        triangles: Vec::new(),
        texts: Vec::new(),
        models: Vec::new(),
    }
}

fn line(kind: u8, points: Vec<Vector3>, thickness: f64, color: Color) -> LinePrimitive {
    LinePrimitive {
        kind,
        pose: ORIGIN,
        thickness,
        scale_invariant: false,
        points,
        color,
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn sphere(p: Point, d: f64, color: Color) -> SpherePrimitive {
    SpherePrimitive {
        pose: Pose { position: at(p), orientation: IDENTITY },
        size: Vector3 { x: d, y: d, z: d },
        color,
    }
}

/// The scene at `time_ns`: `positions[i]` is robot i's newest position (None: not heard), the
/// graph says who is in it and who neighbours whom, `centres` are the Gaussians' centres.
/// Robots outside the graph are drawn grey and have no cell.
pub fn build_scene(
    region: &Region,
    centres: &[Point],
    positions: &[Option<Point>],
    graph: Option<&GraphSample>,
    time_ns: u64,
    cells: &mut CellBuilder,
) -> SceneUpdate {
    let time = Time::from_ns(time_ns);
    let diameter = region.diameter();
    let width = diameter * 0.004;
    let outline = line(1, region.vertices().iter().map(|&p| at(p)).collect(), 2.0 * width, OUTLINE);
    let in_graph = |i: usize| graph.is_some_and(|g| i < g.member.len() && g.member[i] != 0);
    let mut cell_lines = Vec::new();
    let mut edge_points = Vec::new();
    for (i, p) in positions.iter().enumerate() {
        let (Some(p), Some(g)) = (p, graph) else { continue };
        if !in_graph(i) {
            continue;
        }
        let nbs = g.neighbours_of(i).iter().filter_map(|&j| {
            positions.get(j as usize).copied().flatten().map(|q| Neighbour { id: u32::from(j), position: q })
        });
        let cell = cells.build(region, i as u32, *p, nbs);
        if !cell.is_empty() {
            cell_lines.push(line(1, cell.iter().map(|&q| at(q)).collect(), width, CELL));
        }
        for &j in g.neighbours_of(i) {
            if let Some(Some(q)) = positions.get(j as usize).filter(|_| (j as usize) > i) {
                edge_points.extend([at(*p), at(*q)]);
            }
        }
    }
    let robots = positions
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.map(|p| sphere(p, diameter * 0.02, if in_graph(i) { ROBOT } else { OUTSIDE })))
        .collect();
    let centres = centres.iter().map(|&c| sphere(c, diameter * 0.012, CENTRE)).collect();
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![
            entity("region", time, vec![outline], Vec::new()),
            entity("cells", time, cell_lines, Vec::new()),
            entity("edges", time, vec![line(2, edge_points, width, EDGE)], Vec::new()),
            entity("robots", time, Vec::new(), robots),
            entity("gaussians", time, Vec::new(), centres),
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph(lists: &[Option<Vec<u32>>]) -> Box<GraphSample> {
        let mut g = Box::new(GraphSample::empty(lists.len() as u32));
        g.set_lists(lists.iter().map(|l| l.as_deref()));
        g
    }

    #[test]
    fn two_robots_split_the_square_and_share_one_edge() {
        let q = Region::unit_square();
        let pos = [Some(Point::new(0.25, 0.5)), Some(Point::new(0.75, 0.5)), None];
        let g = graph(&[Some(vec![1]), Some(vec![0]), None]);
        let s =
            build_scene(&q, &[Point::new(0.5, 0.5)], &pos, Some(&g), 1_500_000_000, &mut CellBuilder::new());
        let e = |id: &str| s.entities.iter().find(|e| e.id == id).unwrap();
        assert_eq!(e("region").timestamp, Time { sec: 1, nsec: 500_000_000 });
        assert_eq!(e("region").lines[0].points.len(), 4);
        let cells = &e("cells").lines;
        assert_eq!(cells.len(), 2);
        // Robot 0's cell is the left half: every vertex at x <= 0.5.
        assert!(cells[0].points.iter().all(|v| v.x <= 0.5 + 1e-12));
        assert!(cells[1].points.iter().all(|v| v.x >= 0.5 - 1e-12));
        assert_eq!(e("edges").lines[0].points.len(), 2, "one edge, drawn once");
        assert_eq!(e("robots").spheres.len(), 2, "the robot not heard is not drawn");
        assert_eq!(e("gaussians").spheres.len(), 1);
    }

    #[test]
    fn robots_outside_the_graph_have_no_cell_and_no_edges() {
        let q = Region::unit_square();
        let pos = [Some(Point::new(0.25, 0.5)), Some(Point::new(0.75, 0.5))];
        let g = graph(&[Some(vec![]), None]);
        let s = build_scene(&q, &[], &pos, Some(&g), 0, &mut CellBuilder::new());
        let e = |id: &str| s.entities.iter().find(|e| e.id == id).unwrap();
        assert_eq!(e("cells").lines.len(), 1);
        assert_eq!(e("cells").lines[0].points.len(), 4, "alone, its cell is Q");
        assert!(e("edges").lines[0].points.is_empty());
        assert_eq!(e("robots").spheres[1].color, OUTSIDE);
        let none = build_scene(&q, &[], &pos, None, 0, &mut CellBuilder::new());
        assert!(none.entities[1].lines.is_empty());
    }

    #[test]
    fn scene_json_has_every_required_field() {
        let q = Region::unit_square();
        let s = build_scene(&q, &[], &[Some(Point::new(0.5, 0.5))], None, 0, &mut CellBuilder::new());
        let v = serde_json::to_value(&s).unwrap();
        let schema: serde_json::Value = serde_json::from_str(crate::outputs::SCENE_UPDATE_SCHEMA).unwrap();
        let entity = &schema["properties"]["entities"]["items"];
        for key in entity["required"].as_array().unwrap() {
            assert!(v["entities"][0].get(key.as_str().unwrap()).is_some(), "missing {key}");
        }
        let line = &entity["properties"]["lines"]["items"];
        for key in line["required"].as_array().unwrap() {
            assert!(v["entities"][0]["lines"][0].get(key.as_str().unwrap()).is_some(), "missing {key}");
        }
    }
}
