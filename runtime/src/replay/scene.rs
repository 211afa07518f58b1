//! A `foxglove.SceneUpdate` (JSON) read as Foxglove reads it, independently of the recorder's
//! writer: the entities of a topic accumulate by `id` (a new one replaces the old), deletions
//! remove those older than their timestamp (one `id`, or all), and an entity with a nonzero
//! `lifetime` is gone that long after its timestamp. What is left at a time is what a frame
//! draws (`frame.rs`). The types are its own, from foxglove's schema, not the recorder's
//! (covey-recorder's `scene`): a field the writer spelt wrong must not read back as right.

use serde::Deserialize;

/// A time as foxglove writes it.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
pub struct Time {
    pub sec: u64,
    pub nsec: u32,
}

impl Time {
    pub fn ns(self) -> u64 {
        self.sec.saturating_mul(1_000_000_000).saturating_add(u64::from(self.nsec))
    }
}

#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq)]
#[serde(default)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(default)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq)]
#[serde(default)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

impl Pose {
    /// `p` (in the pose's frame) in its parent's plane z = 0, seen from above: rotated by the
    /// orientation, moved by the position, z dropped.
    pub fn apply(&self, p: Vector3) -> (f64, f64) {
        let Quaternion { x, y, z, w } = self.orientation;
        let n = (x * x + y * y + z * z + w * w).sqrt();
        let (x, y, z, w) = if n > 0.0 { (x / n, y / n, z / n, w / n) } else { (0.0, 0.0, 0.0, 1.0) };
        // The first two rows of the rotation matrix of a unit quaternion.
        let rx =
            (1.0 - 2.0 * (y * y + z * z)) * p.x + 2.0 * (x * y - z * w) * p.y + 2.0 * (x * z + y * w) * p.z;
        let ry =
            2.0 * (x * y + z * w) * p.x + (1.0 - 2.0 * (x * x + z * z)) * p.y + 2.0 * (y * z - x * w) * p.z;
        (rx + self.position.x, ry + self.position.y)
    }
}

/// A colour, each channel 0 to 1.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq)]
#[serde(default)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

/// `foxglove.LineType`.
pub const LINE_STRIP: u8 = 0;
pub const LINE_LOOP: u8 = 1;
pub const LINE_LIST: u8 = 2;

#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(default)]
pub struct LinePrimitive {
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

impl LinePrimitive {
    /// The vertices in drawing order (through `indices` if it has any; an index past the
    /// points is left out), each with its colour (`colors` per vertex if given, else `color`).
    pub fn vertices(&self) -> Vec<((f64, f64), Color)> {
        let at = |i: usize| {
            let c = if self.colors.is_empty() { self.color } else { self.colors.get(i).copied()? };
            Some((self.pose.apply(*self.points.get(i)?), c))
        };
        if self.indices.is_empty() {
            (0..self.points.len()).filter_map(at).collect()
        } else {
            self.indices.iter().filter_map(|&i| at(i as usize)).collect()
        }
    }

    /// The segments the line type makes of `vertices`: `(from, to)` index pairs.
    pub fn segments(&self, vertices: usize) -> Vec<(usize, usize)> {
        match self.kind {
            LINE_LIST => (0..vertices / 2).map(|k| (2 * k, 2 * k + 1)).collect(),
            LINE_LOOP if vertices > 2 => (0..vertices).map(|k| (k, (k + 1) % vertices)).collect(),
            _ => (1..vertices).map(|k| (k - 1, k)).collect(),
        }
    }
}

#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(default)]
pub struct SpherePrimitive {
    pub pose: Pose,
    pub size: Vector3,
    pub color: Color,
}

#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(default)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: String,
    pub id: String,
    pub lifetime: Time,
    pub spheres: Vec<SpherePrimitive>,
    pub lines: Vec<LinePrimitive>,
    pub arrows: Vec<serde_json::Value>,
    pub cubes: Vec<serde_json::Value>,
    pub cylinders: Vec<serde_json::Value>,
    pub triangles: Vec<serde_json::Value>,
    pub texts: Vec<serde_json::Value>,
    pub models: Vec<serde_json::Value>,
}

impl SceneEntity {
    /// Primitives a frame does not draw, by kind, with their counts.
    pub fn not_drawn(&self) -> [(&'static str, usize); 6] {
        [
            ("arrows", self.arrows.len()),
            ("cubes", self.cubes.len()),
            ("cylinders", self.cylinders.len()),
            ("triangles", self.triangles.len()),
            ("texts", self.texts.len()),
            ("models", self.models.len()),
        ]
    }
}

/// `foxglove.SceneEntityDeletionType`.
pub const DELETE_MATCHING_ID: u8 = 0;
pub const DELETE_ALL: u8 = 1;

#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(default)]
pub struct SceneEntityDeletion {
    pub timestamp: Time,
    #[serde(rename = "type")]
    pub kind: u8,
    pub id: String,
}

#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
pub struct SceneUpdate {
    #[serde(default)]
    pub deletions: Vec<SceneEntityDeletion>,
    #[serde(default)]
    pub entities: Vec<SceneEntity>,
}

/// The entities of one scene topic as they stand after the updates applied so far, in the order
/// they first appeared (a replaced entity keeps its place).
#[derive(Clone, Debug, Default)]
pub struct SceneState {
    entities: Vec<SceneEntity>,
    /// Updates applied.
    pub updates: u64,
}

impl SceneState {
    /// Applies one update: its deletions, then its entities.
    pub fn apply(&mut self, u: SceneUpdate) {
        for d in &u.deletions {
            let before = d.timestamp.ns();
            self.entities.retain(|e| {
                let matches = d.kind == DELETE_ALL || (d.kind == DELETE_MATCHING_ID && e.id == d.id);
                !(matches && e.timestamp.ns() < before)
            });
        }
        for e in u.entities {
            match self.entities.iter_mut().find(|old| old.id == e.id) {
                Some(old) => *old = e,
                None => self.entities.push(e),
            }
        }
        self.updates += 1;
    }

    /// The entities visible at `t_ns` (those whose lifetime has run out are not).
    pub fn visible_at(&self, t_ns: u64) -> Vec<&SceneEntity> {
        let alive = |e: &&SceneEntity| {
            let life = e.lifetime.ns();
            life == 0 || e.timestamp.ns().saturating_add(life) > t_ns
        };
        self.entities.iter().filter(alive).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn update(json: &str) -> SceneUpdate {
        serde_json::from_str(json).unwrap()
    }

    #[test]
    fn entities_replace_by_id_keep_their_place_and_are_deleted_and_expire() {
        let mut s = SceneState::default();
        s.apply(update(
            r#"{"deletions":[],"entities":[
                {"id":"a","timestamp":{"sec":1,"nsec":0},"spheres":[{"size":{"x":1,"y":1,"z":1}}]},
                {"id":"b","timestamp":{"sec":1,"nsec":0},"lifetime":{"sec":2,"nsec":0}}]}"#,
        ));
        s.apply(update(r#"{"entities":[{"id":"a","timestamp":{"sec":2,"nsec":0}}]}"#));
        let ids = |s: &SceneState, t: u64| s.visible_at(t).iter().map(|e| e.id.clone()).collect::<Vec<_>>();
        assert_eq!(ids(&s, 2_000_000_000), ["a", "b"], "a replaced in place");
        assert!(s.visible_at(0)[0].spheres.is_empty(), "the newer a has no sphere");
        assert_eq!(ids(&s, 3_000_000_000), ["a"], "b's lifetime of 2 s from 1 s is over at 3 s");
        // A deletion removes only what is older than its timestamp.
        s.apply(update(r#"{"deletions":[{"type":0,"id":"a","timestamp":{"sec":2,"nsec":0}}]}"#));
        assert_eq!(ids(&s, 0), ["a", "b"]);
        s.apply(update(r#"{"deletions":[{"type":1,"id":"","timestamp":{"sec":5,"nsec":0}}]}"#));
        assert!(ids(&s, 0).is_empty());
        assert_eq!(s.updates, 4);
    }

    #[test]
    fn lines_are_cut_into_segments_by_their_type_and_indices() {
        let mut l = LinePrimitive { kind: LINE_LOOP, ..Default::default() };
        assert_eq!(l.segments(3), [(0, 1), (1, 2), (2, 0)]);
        l.kind = LINE_STRIP;
        assert_eq!(l.segments(3), [(0, 1), (1, 2)]);
        l.kind = LINE_LIST;
        assert_eq!(l.segments(5), [(0, 1), (2, 3)], "an odd last point is no segment");
        l.points = vec![Vector3 { x: 1.0, y: 0.0, z: 0.0 }, Vector3 { x: 0.0, y: 2.0, z: 0.0 }];
        l.indices = vec![1, 0, 7];
        l.color = Color { r: 1.0, g: 0.0, b: 0.0, a: 1.0 };
        let v = l.vertices();
        assert_eq!(v.iter().map(|(p, _)| *p).collect::<Vec<_>>(), [(0.0, 2.0), (1.0, 0.0)]);
        assert_eq!(v[0].1, l.color);
    }

    #[test]
    fn a_pose_rotates_then_moves() {
        // A quarter turn about z (w = cos 45°, z = sin 45°), then 10 along x.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let pose = Pose {
            position: Vector3 { x: 10.0, y: 0.0, z: 5.0 },
            orientation: Quaternion { x: 0.0, y: 0.0, z: h, w: h },
        };
        let (x, y) = pose.apply(Vector3 { x: 1.0, y: 0.0, z: 0.0 });
        assert!((x - 10.0).abs() < 1e-12 && (y - 1.0).abs() < 1e-12, "({x}, {y})");
        assert_eq!(Pose::default().apply(Vector3 { x: 0.5, y: 0.25, z: 3.0 }), (0.5, 0.25));
    }
}
