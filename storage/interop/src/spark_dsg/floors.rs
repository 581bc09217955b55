//! A building's rooms grouped into floors by height.

/// Two rooms whose heights differ by more than this are on different floors (a storey is about
/// 3 m; the places of one floor spread over a metre or so).
pub const FLOOR_GAP_M: f64 = 2.0;

/// One floor: its rooms and its height (the mean height of what it holds).
#[derive(Clone, Debug, PartialEq)]
pub struct Floor {
    /// Rooms, by id, lowest first.
    pub rooms: Vec<u64>,
    /// Height in metres.
    pub height: f64,
}

/// Groups `rooms` (id and height) into floors, lowest first: sorted by height, a new floor
/// starts where the gap to the room below exceeds [`FLOOR_GAP_M`].
pub fn floors(mut rooms: Vec<(u64, f64)>) -> Vec<Floor> {
    rooms.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    let mut floors: Vec<Floor> = Vec::new();
    let mut last_height = f64::NEG_INFINITY;
    let mut sum = 0.0;
    for (id, height) in rooms {
        let gap = height - last_height;
        match floors.last_mut() {
            Some(floor) if gap <= FLOOR_GAP_M => floor.rooms.push(id),
            _ => {
                if let Some(floor) = floors.last_mut() {
                    floor.height = sum / floor.rooms.len() as f64;
                }
                sum = 0.0;
                floors.push(Floor {
                    rooms: vec![id],
                    height,
                });
            }
        }
        sum += height;
        last_height = height;
    }
    if let Some(floor) = floors.last_mut() {
        floor.height = sum / floor.rooms.len() as f64;
    }
    floors
}

/// The index of the floor whose height is nearest `height` (0 without floors).
pub fn nearest(floors: &[Floor], height: f64) -> usize {
    (0..floors.len())
        .min_by(|&a, &b| {
            let da = (floors[a].height - height).abs();
            let db = (floors[b].height - height).abs();
            da.total_cmp(&db)
        })
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rooms_split_into_floors_at_gaps_over_two_metres() {
        let rooms = vec![(1, 0.5), (2, 1.2), (3, 3.9), (4, 4.1), (5, 1.0)];
        let floors = floors(rooms);
        assert_eq!(floors.len(), 2);
        assert_eq!(floors[0].rooms, vec![1, 5, 2]);
        assert_eq!(floors[1].rooms, vec![3, 4]);
        assert!((floors[0].height - 0.9).abs() < 1e-12);
        assert_eq!(nearest(&floors, 3.0), 1);
        assert_eq!(nearest(&floors, 1.9), 0);
        assert_eq!(nearest(&[], 1.0), 0);
    }
}
