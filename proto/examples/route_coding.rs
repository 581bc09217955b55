//! What a route's protobuf coding costs in three layouts, on synthetic routes of a cross-city
//! plan's size (240 poses: about a 1,000-target city's; 800: about a 10,000-target one's).
//!
//! - **nested**: `spade.v1.Route` as it is: a `RoutePose` message per pose, its position a
//!   nested `Vec3`;
//! - **flat**: the same with the position's three doubles inline in the pose;
//! - **columnar**: a segment's poses as parallel packed arrays (ids, levels, targets, positions,
//!   edges, costs).
//!
//! ```sh
//! cargo run --release -p spade-proto --example route_coding
//! ```
//!
//! Prints, per size, each layout's encoded bytes and the median encode and decode time (µs) of
//! nine rounds of 200.

use std::time::Instant;

use prost::Message;
use spade_proto::v1;

/// A segment with its poses as parallel packed arrays.
#[derive(Clone, PartialEq, Message)]
struct ColumnarSegment {
    #[prost(uint64, tag = "1")]
    from_target_id: u64,
    #[prost(uint64, tag = "2")]
    to_target_id: u64,
    #[prost(uint64, repeated, tag = "3")]
    level_ids: Vec<u64>,
    #[prost(uint64, repeated, tag = "4")]
    pose_ids: Vec<u64>,
    #[prost(uint64, repeated, tag = "5")]
    pose_level_ids: Vec<u64>,
    #[prost(uint64, repeated, tag = "6")]
    pose_target_ids: Vec<u64>,
    /// x, y, z per pose.
    #[prost(double, repeated, tag = "7")]
    positions: Vec<f64>,
    #[prost(uint64, repeated, tag = "8")]
    via_edge_ids: Vec<u64>,
    #[prost(double, repeated, tag = "9")]
    edge_costs_m: Vec<f64>,
}

#[derive(Clone, PartialEq, Message)]
struct ColumnarRoute {
    #[prost(message, repeated, tag = "10")]
    segments: Vec<ColumnarSegment>,
}

/// A pose with its position inline.
#[derive(Clone, PartialEq, Message)]
struct FlatPose {
    #[prost(uint64, tag = "1")]
    pose_id: u64,
    #[prost(uint64, tag = "2")]
    level_id: u64,
    #[prost(uint64, tag = "3")]
    target_id: u64,
    #[prost(double, tag = "4")]
    x: f64,
    #[prost(double, tag = "5")]
    y: f64,
    #[prost(double, tag = "6")]
    z: f64,
    #[prost(uint64, tag = "7")]
    via_edge_id: u64,
    #[prost(double, tag = "8")]
    edge_cost_m: f64,
}

#[derive(Clone, PartialEq, Message)]
struct FlatSegment {
    #[prost(uint64, tag = "1")]
    from_target_id: u64,
    #[prost(uint64, tag = "2")]
    to_target_id: u64,
    #[prost(uint64, repeated, tag = "3")]
    level_ids: Vec<u64>,
    #[prost(message, repeated, tag = "4")]
    poses: Vec<FlatPose>,
}

#[derive(Clone, PartialEq, Message)]
struct FlatRoute {
    #[prost(message, repeated, tag = "10")]
    segments: Vec<FlatSegment>,
}

/// The same route in the three layouts: `segments` segments of `poses_per_segment` poses, with
/// ids of a generated city's size (six digits).
fn routes(segments: usize, poses_per_segment: usize) -> (v1::Route, FlatRoute, ColumnarRoute) {
    let mut last_id = 200_000_u64;
    let mut next_id = || {
        last_id += 7;
        last_id
    };
    let mut nested = v1::Route::default();
    let mut flat = FlatRoute::default();
    let mut columnar = ColumnarRoute::default();
    for s in 0..segments {
        let (from_target_id, to_target_id) = (next_id(), next_id());
        let level_ids = vec![next_id(), next_id()];
        let level_id = level_ids[0];
        let mut nested_segment = v1::Segment {
            from_target_id,
            to_target_id,
            level_ids: level_ids.clone(),
            poses: Vec::new(),
        };
        let mut flat_segment = FlatSegment {
            from_target_id,
            to_target_id,
            level_ids: level_ids.clone(),
            poses: Vec::new(),
        };
        let mut columnar_segment = ColumnarSegment {
            from_target_id,
            to_target_id,
            level_ids,
            ..ColumnarSegment::default()
        };
        for p in 0..poses_per_segment {
            let (pose_id, via_edge_id) = (next_id(), next_id());
            let (x, y, z) = (s as f64 * 12.345_678, p as f64 * 3.333_3, 1.5);
            let edge_cost_m = 3.21;
            nested_segment.poses.push(v1::RoutePose {
                pose_id,
                level_id,
                target_id: from_target_id,
                position: Some(v1::Vec3 { x, y, z }),
                via_edge_id,
                edge_cost_m,
            });
            flat_segment.poses.push(FlatPose {
                pose_id,
                level_id,
                target_id: from_target_id,
                x,
                y,
                z,
                via_edge_id,
                edge_cost_m,
            });
            columnar_segment.pose_ids.push(pose_id);
            columnar_segment.pose_level_ids.push(level_id);
            columnar_segment.pose_target_ids.push(from_target_id);
            columnar_segment.positions.extend([x, y, z]);
            columnar_segment.via_edge_ids.push(via_edge_id);
            columnar_segment.edge_costs_m.push(edge_cost_m);
        }
        nested.segments.push(nested_segment);
        flat.segments.push(flat_segment);
        columnar.segments.push(columnar_segment);
    }
    (nested, flat, columnar)
}

/// Median over nine rounds of the mean time of 200 runs of `work`, microseconds.
fn median_us(mut work: impl FnMut()) -> f64 {
    let mut rounds: Vec<f64> = (0..9)
        .map(|_| {
            let started = Instant::now();
            for _ in 0..200 {
                work();
            }
            started.elapsed().as_secs_f64() * 1e6 / 200.0
        })
        .collect();
    rounds.sort_by(f64::total_cmp);
    rounds[rounds.len() / 2]
}

/// `layout: N bytes, encode E µs, decode D µs` for one message type.
fn measure<M: Message + Default>(layout: &str, message: &M) -> String {
    let bytes = message.encode_to_vec();
    let encode = median_us(|| {
        std::hint::black_box(message.encode_to_vec());
    });
    let decode = median_us(|| {
        std::hint::black_box(M::decode(bytes.as_slice()).expect("the message just encoded"));
    });
    format!(
        "{layout}: {} bytes, encode {encode:.1} µs, decode {decode:.1} µs",
        bytes.len()
    )
}

fn main() {
    for (segments, poses_per_segment) in [(60, 4), (200, 4)] {
        let (nested, flat, columnar) = routes(segments, poses_per_segment);
        println!(
            "{} poses | {} | {} | {}",
            segments * poses_per_segment,
            measure("nested", &nested),
            measure("flat", &flat),
            measure("columnar", &columnar)
        );
    }
}
