//! Small maps for the shells' unit tests.

/// Four 2 m × 1 m areas in a row, A–B–C–D, stations at both ends.
pub const CORRIDOR: &str = r#"
name = "corridor"
[[area]]
id = "A"
polygon = [[0, 0], [2, 0], [2, 1], [0, 1]]
station = true
[[area]]
id = "B"
polygon = [[2, 0], [4, 0], [4, 1], [2, 1]]
[[area]]
id = "C"
polygon = [[4, 0], [6, 0], [6, 1], [4, 1]]
[[area]]
id = "D"
polygon = [[6, 0], [8, 0], [8, 1], [6, 1]]
station = true
[[interface]]
id = "AB"
areas = ["A", "B"]
segment = [[2, 0], [2, 1]]
[[interface]]
id = "BC"
areas = ["B", "C"]
segment = [[4, 0], [4, 1]]
[[interface]]
id = "CD"
areas = ["C", "D"]
segment = [[6, 0], [6, 1]]
"#;
