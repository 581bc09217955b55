//! The demo's drawing: the city, the route travelled, the obstructions and where the server
//! replanned, as one SVG.

use std::collections::BTreeMap;

use spade_client::v1;
use spade_model::{Layer, NodeId, Relation};
use spade_sim::{City, HiddenObstruction};
use svg::Document;
use svg::node::element::{Circle, Line, Polyline, Rectangle, Text};

use super::Mission;

/// The map-to-drawing transform, and the sizes that follow from the city's extent.
struct Canvas {
    min_x: f64,
    max_y: f64,
    margin: f64,
    /// Room above the map for the title and the legend.
    header: f64,
    width: f64,
    height: f64,
    font: f64,
    stroke: f64,
    marker_r: f64,
}

impl Canvas {
    fn of(city: &City) -> Canvas {
        let (mut min_x, mut min_y, mut max_x, mut max_y) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for node in &city.nodes {
            min_x = min_x.min(node.position[0]);
            max_x = max_x.max(node.position[0]);
            min_y = min_y.min(node.position[1]);
            max_y = max_y.max(node.position[1]);
        }
        let margin = 20.0;
        let width = max_x - min_x + 2.0 * margin;
        // Text is sized to the drawing, so that it reads the same for any city size.
        let font = width / 60.0;
        let header = 3.5 * font;
        let height = max_y - min_y + 2.0 * margin + header;
        Canvas {
            min_x,
            max_y,
            margin,
            header,
            width,
            height,
            font,
            stroke: (width.max(height) / 800.0).max(0.3),
            marker_r: (width / 180.0).max(3.0),
        }
    }

    fn x(&self, x: f64) -> f64 {
        x - self.min_x + self.margin
    }

    /// SVG's y grows downwards; the map's y grows northwards.
    fn y(&self, y: f64) -> f64 {
        self.max_y - y + self.margin + self.header
    }
}

/// The SVG: streets (ground-level traversable pose edges), targets, obstructions (perceived ones
/// filled), the trajectory, and the repair markers.
pub(super) fn draw(city: &City, mission: &Mission, obstructions: &[HiddenObstruction]) -> String {
    let canvas = Canvas::of(city);
    let mut document = Document::new()
        .set("viewBox", (0.0, 0.0, canvas.width, canvas.height))
        .set("width", 1000)
        .set("height", (1000.0 * canvas.height / canvas.width).round())
        .set("font-family", "sans-serif")
        .add(
            Rectangle::new()
                .set("width", canvas.width)
                .set("height", canvas.height)
                .set("fill", "#fbfbf8"),
        );
    document = streets(document, city, &canvas);
    document = targets(document, city, mission, &canvas);
    document = obstacles(document, obstructions, mission, &canvas);
    document = route(document, mission, &canvas);
    document = captions(document, city, mission, &canvas);
    document.to_string()
}

/// Ground-level traversable edges between poses.
fn streets(mut document: Document, city: &City, canvas: &Canvas) -> Document {
    let positions: BTreeMap<NodeId, [f64; 3]> = city
        .nodes
        .iter()
        .map(|node| (node.id, node.position))
        .collect();
    let layer_of: BTreeMap<NodeId, Layer> = city
        .nodes
        .iter()
        .map(|node| (node.id, node.layer()))
        .collect();
    for edge in &city.edges {
        let Relation::Traversable { .. } = edge.relation else {
            continue;
        };
        let ends = (positions.get(&edge.src), positions.get(&edge.dst));
        let (Some(a), Some(b)) = ends else { continue };
        let poses = layer_of.get(&edge.src) == Some(&Layer::Pose)
            && layer_of.get(&edge.dst) == Some(&Layer::Pose);
        if !poses || a[2] > 3.0 || b[2] > 3.0 {
            continue;
        }
        document = document.add(
            Line::new()
                .set("x1", canvas.x(a[0]))
                .set("y1", canvas.y(a[1]))
                .set("x2", canvas.x(b[0]))
                .set("y2", canvas.y(b[1]))
                .set("stroke", "#c8c8c8")
                .set("stroke-width", canvas.stroke),
        );
    }
    document
}

/// Every target; the mission's goals in green.
fn targets(mut document: Document, city: &City, mission: &Mission, canvas: &Canvas) -> Document {
    for node in city
        .nodes
        .iter()
        .filter(|node| node.layer() == Layer::Target)
    {
        let goal = mission.goal_targets.contains(&node.id);
        document = document.add(
            Rectangle::new()
                .set("x", canvas.x(node.position[0]) - 6.0)
                .set("y", canvas.y(node.position[1]) - 6.0)
                .set("width", 12.0)
                .set("height", 12.0)
                .set("fill", if goal { "#2e8b57" } else { "#9aa7b8" })
                .set("opacity", 0.8),
        );
    }
    document
}

/// The hidden obstructions: filled where the robot perceived them.
fn obstacles(
    mut document: Document,
    obstructions: &[HiddenObstruction],
    mission: &Mission,
    canvas: &Canvas,
) -> Document {
    for (slot, obstruction) in obstructions.iter().enumerate() {
        let seen = mission.perceived.contains(&slot);
        document = document.add(
            Rectangle::new()
                .set("x", canvas.x(obstruction.min_m[0]))
                .set("y", canvas.y(obstruction.max_m[1]))
                .set(
                    "width",
                    (obstruction.max_m[0] - obstruction.min_m[0]).max(0.5),
                )
                .set(
                    "height",
                    (obstruction.max_m[1] - obstruction.min_m[1]).max(0.5),
                )
                .set("fill", if seen { "#d62728" } else { "none" })
                .set("stroke", "#d62728")
                .set("stroke-width", canvas.stroke),
        );
    }
    document
}

/// The trajectory, a dot per event where it happened, and the start.
fn route(mut document: Document, mission: &Mission, canvas: &Canvas) -> Document {
    let points: Vec<String> = mission
        .trajectory_m
        .iter()
        .map(|point| format!("{:.2},{:.2}", canvas.x(point[0]), canvas.y(point[1])))
        .collect();
    document = document.add(
        Polyline::new()
            .set("points", points.join(" "))
            .set("fill", "none")
            .set("stroke", "#1f5fbf")
            .set("stroke-width", 2.5 * canvas.stroke)
            .set("stroke-linejoin", "round"),
    );
    for marker in &mission.markers {
        let colour = match marker.kind {
            v1::EventKind::GeometricDetour => "#ff9f1c",
            v1::EventKind::LocalReplan => "#8e44ad",
            v1::EventKind::GlobalReplan => "#d62728",
            v1::EventKind::Reached => "#2e8b57",
            v1::EventKind::Unreachable => "#000000",
            v1::EventKind::Plan | v1::EventKind::Unspecified => "#1f5fbf",
        };
        document = document.add(
            Circle::new()
                .set("cx", canvas.x(marker.position_m[0]))
                .set("cy", canvas.y(marker.position_m[1]))
                .set("r", canvas.marker_r)
                .set("fill", colour)
                .set("stroke", "white")
                .set("stroke-width", canvas.stroke),
        );
    }
    if let Some(start) = mission.trajectory_m.first() {
        document = document.add(
            Circle::new()
                .set("cx", canvas.x(start[0]))
                .set("cy", canvas.y(start[1]))
                .set("r", 1.6 * canvas.marker_r)
                .set("fill", "#1f5fbf"),
        );
    }
    document
}

/// The title and the legend above the map.
fn captions(mut document: Document, city: &City, mission: &Mission, canvas: &Canvas) -> Document {
    let font = canvas.font;
    let legend = [
        "blue: route travelled from the start (large dot) · green squares: targets inspected",
        "red boxes: obstructions perceived (outline: never seen) · dots: geometric detour \
         (orange), local replan (purple), global replan (red), goal reached (green)",
    ];
    document = document.add(
        Text::new(format!(
            "SPADE demo: {} targets, {} goals reached of {}",
            city.config.targets,
            mission.reached,
            mission.goal_targets.len()
        ))
        .set("x", canvas.margin)
        .set("y", 1.2 * font)
        .set("font-size", 1.2 * font),
    );
    for (line, text) in legend.iter().enumerate() {
        document = document.add(
            Text::new(*text)
                .set("x", canvas.margin)
                .set("y", (2.2 + 0.9 * line as f64) * font)
                .set("font-size", 0.7 * font)
                .set("fill", "#444"),
        );
    }
    document
}
