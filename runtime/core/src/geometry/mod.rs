//! Plane geometry: points, the convex region Q, convex polygon clipping, Voronoi cells and the
//! Delaunay neighbour graph.

mod graph;
mod point;
pub mod polygon;
mod region;
mod voronoi;

pub use graph::NeighbourGraph;
pub use point::Point;
pub use region::Region;
pub use voronoi::{CellBuilder, Neighbour};
