use super::{polygon, Point, Region};
use alloc::vec::Vec;

/// What a robot knows of one neighbour when it builds its cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbour {
    pub id: u32,
    pub position: Point,
}

/// Builds Voronoi cells clipped to Q, reusing its two vertex buffers (no allocation once they
/// have grown to the largest cell seen).
///
/// Cell of robot i: Q clipped by the half-plane `|q - p_i| <= |q - p_j|` of each neighbour j, in
/// the order the neighbours are given (callers give them by ascending id, which makes the
/// floating-point result a function of the neighbour set alone).
///
/// Coincident robots: a neighbour at exactly the same position with a smaller id owns the shared
/// cell, so this robot's cell is empty; one with a larger id is ignored. The tie breaks itself on the
/// next step, when the owner moves towards its centroid.
#[derive(Clone, Debug, Default)]
pub struct CellBuilder {
    cell: Vec<Point>,
    scratch: Vec<Point>,
}

impl CellBuilder {
    pub fn new() -> Self {
        Self::default()
    }

    /// A builder whose buffers hold cells of up to `vertices` vertices without growing.
    pub fn with_capacity(vertices: usize) -> Self {
        CellBuilder { cell: Vec::with_capacity(vertices), scratch: Vec::with_capacity(vertices) }
    }

    /// Makes room for cells of up to `vertices` vertices in both buffers, so that building them
    /// allocates nothing.
    pub fn reserve(&mut self, vertices: usize) {
        self.cell.reserve(vertices.saturating_sub(self.cell.len()));
        self.scratch.reserve(vertices.saturating_sub(self.scratch.len()));
    }

    /// Vertices the buffers hold without growing.
    pub fn capacity(&self) -> usize {
        self.cell.capacity().min(self.scratch.capacity())
    }

    /// Computes the cell of robot `id` at `position`, counter-clockwise; empty when the robot is
    /// shadowed by a coincident robot.
    pub fn build<I>(&mut self, region: &Region, id: u32, position: Point, neighbours: I) -> &[Point]
    where
        I: IntoIterator<Item = Neighbour>,
    {
        self.cell.clear();
        self.cell.extend_from_slice(region.vertices());
        for nb in neighbours {
            if nb.position == position {
                if nb.id < id {
                    self.cell.clear();
                    break;
                }
                continue;
            }
            let normal = nb.position - position;
            let offset = normal.dot(position.midpoint(nb.position));
            polygon::clip_half_plane(&self.cell, normal, offset, &mut self.scratch);
            core::mem::swap(&mut self.cell, &mut self.scratch);
            if self.cell.is_empty() {
                break;
            }
        }
        &self.cell
    }

    /// The most recently built cell.
    pub fn cell(&self) -> &[Point] {
        &self.cell
    }
}
