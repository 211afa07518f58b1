#[cfg(feature = "delaunay")]
use super::Point;
#[cfg(feature = "delaunay")]
use crate::error::GraphError;
#[cfg(feature = "delaunay")]
use alloc::collections::BTreeMap;
#[cfg(feature = "delaunay")]
use alloc::vec;
use alloc::vec::Vec;
#[cfg(feature = "delaunay")]
use spade::{DelaunayTriangulation, Point2, Triangulation};

/// The Delaunay (Voronoi-neighbour) graph of the robot positions, as sorted adjacency lists.
///
/// A robot only ever reads its own neighbour list (given to [`crate::Controller`] as
/// [`crate::NeighbourState`]s); triangulating the whole swarm ([`NeighbourGraph::delaunay`]) is
/// discovery's and the simulator's job and needs the `delaunay` feature (spade, which needs std).
///
/// Robots at exactly the same position: the first (lowest index) is in the triangulation, each
/// later one is linked to it alone (see [`crate::geometry::CellBuilder`] for their cells). With
/// all robots collinear the graph is the path along the line; with one robot it has no edges.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct NeighbourGraph {
    offsets: Vec<u32>,
    targets: Vec<u32>,
}

impl NeighbourGraph {
    /// Triangulates `positions` (robot i at index i).
    ///
    /// # Errors
    /// A non-finite or out-of-range coordinate.
    #[cfg(feature = "delaunay")]
    pub fn delaunay(positions: &[Point]) -> Result<Self, GraphError> {
        let n = positions.len();
        if n > u32::MAX as usize {
            return Err(GraphError::TooManyRobots { count: n });
        }
        // Robots at one position: the first is triangulated, the others are its duplicates.
        let mut first_at: BTreeMap<(u64, u64), u32> = BTreeMap::new();
        let mut owner: Vec<u32> = Vec::with_capacity(n);
        let mut unique: Vec<Point2<f64>> = Vec::with_capacity(n);
        let mut duplicate_of: Vec<Option<u32>> = vec![None; n];
        for (i, p) in positions.iter().enumerate() {
            if !p.is_finite() {
                return Err(GraphError::NonFinitePosition { robot: i });
            }
            let q = spade::mitigate_underflow(Point2::new(p.x, p.y));
            // +0.0 and -0.0 are one position.
            let key = ((q.x + 0.0).to_bits(), (q.y + 0.0).to_bits());
            match first_at.get(&key) {
                Some(&o) => duplicate_of[i] = Some(o),
                None => {
                    first_at.insert(key, i as u32);
                    owner.push(i as u32);
                    unique.push(q);
                }
            }
        }
        // Bulk loading (O(n log n)) keeps the input order: vertex k is owner[k].
        let triangulation: DelaunayTriangulation<Point2<f64>> =
            DelaunayTriangulation::bulk_load_stable(unique).map_err(|_| {
                let robot =
                    positions.iter().position(|p| p.x.abs() > 1e100 || p.y.abs() > 1e100).unwrap_or(0);
                GraphError::OutOfRange { robot }
            })?;
        if triangulation.num_vertices() != owner.len() {
            // Positions that differ in bits but not to spade (cannot happen after the key above,
            // but a wrong graph would be worse than an error).
            return Err(GraphError::OutOfRange { robot: 0 });
        }
        let mut degree = vec![0u32; n];
        let mut edges: Vec<(u32, u32)> = Vec::with_capacity(3 * n);
        for edge in triangulation.undirected_edges() {
            let [a, b] = edge.vertices();
            let (a, b) = (owner[a.fix().index()], owner[b.fix().index()]);
            edges.push((a, b));
        }
        for (i, d) in duplicate_of.iter().enumerate() {
            if let Some(o) = d {
                edges.push((*o, i as u32));
            }
        }
        for &(a, b) in &edges {
            degree[a as usize] += 1;
            degree[b as usize] += 1;
        }
        let mut offsets = Vec::with_capacity(n + 1);
        offsets.push(0u32);
        for d in &degree {
            offsets.push(offsets.last().copied().unwrap_or(0) + d);
        }
        let mut fill: Vec<u32> = offsets[..n].to_vec();
        let mut targets = vec![0u32; edges.len() * 2];
        for &(a, b) in &edges {
            targets[fill[a as usize] as usize] = b;
            fill[a as usize] += 1;
            targets[fill[b as usize] as usize] = a;
            fill[b as usize] += 1;
        }
        for i in 0..n {
            targets[offsets[i] as usize..offsets[i + 1] as usize].sort_unstable();
        }
        Ok(NeighbourGraph { offsets, targets })
    }

    /// A graph from explicit adjacency lists (each sorted and deduplicated here).
    pub fn from_adjacency(lists: &[Vec<u32>]) -> Self {
        let mut offsets = Vec::with_capacity(lists.len() + 1);
        let mut targets = Vec::new();
        offsets.push(0);
        for list in lists {
            let mut l = list.clone();
            l.sort_unstable();
            l.dedup();
            targets.extend_from_slice(&l);
            offsets.push(targets.len() as u32);
        }
        NeighbourGraph { offsets, targets }
    }

    /// The number of robots.
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Robot `i`'s neighbours, by ascending id.
    ///
    /// # Panics
    /// If `i` is not a robot of the graph.
    pub fn neighbours(&self, i: usize) -> &[u32] {
        &self.targets[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// The number of undirected edges.
    pub fn edge_count(&self) -> usize {
        self.targets.len() / 2
    }

    /// The largest degree.
    pub fn max_degree(&self) -> usize {
        (0..self.len()).map(|i| self.neighbours(i).len()).max().unwrap_or(0)
    }

    /// Checks the graph's invariants: sorted, no self loops, no duplicates, symmetric. Returns the
    /// first violation as text. Called from tests.
    pub fn sanity_check(&self) -> Result<(), &'static str> {
        for i in 0..self.len() {
            let nbs = self.neighbours(i);
            if nbs.windows(2).any(|w| w[0] >= w[1]) {
                return Err("an adjacency list is unsorted or has a duplicate");
            }
            for &j in nbs {
                if j as usize == i {
                    return Err("a robot is its own neighbour");
                }
                if j as usize >= self.len() {
                    return Err("a neighbour index is out of range");
                }
                if self.neighbours(j as usize).binary_search(&(i as u32)).is_err() {
                    return Err("the graph is not symmetric");
                }
            }
        }
        Ok(())
    }
}
