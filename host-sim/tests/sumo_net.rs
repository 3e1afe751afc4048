//! `sumo::read_net` on a netgenerate grid and on hand-written additional files.

mod sumo_common;

use civs_firmware::messages::ObjectClass;
use civs_sim::sumo::{read_net, SumoError};
use civs_sim::world::JunctionControl;

#[test]
fn the_town02_sized_grid_has_16_signalised_junctions_and_48_lanes() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let map = read_net(&net, None).unwrap();
    assert_eq!(map.name, "grid");
    // 4 × 4 junctions, all traffic lights; internal junctions are not junctions.
    assert_eq!(map.junctions.len(), 16);
    assert!(map
        .junctions
        .iter()
        .all(|j| j.control == JunctionControl::TrafficLight));
    let b1 = map.junctions.iter().find(|j| j.id == "B1").unwrap();
    assert_eq!(b1.center, (65.0, 65.0));
    // 24 street segments × 2 directions; internal `:` lanes skipped.
    assert_eq!(map.lanes.len(), 48);
    assert!(map
        .lanes
        .iter()
        .all(|l| !l.id.starts_with(':') && l.width == 3.2 && (l.speed_limit - 13.89).abs() < 1e-4));
    // Junctions span 0…195 m; the outermost lane centres are half a lane (1.6 m) outside.
    let ((x0, y0), (x1, y1)) = map.bounds;
    for (got, want) in [(x0, -1.6), (y0, -1.6), (x1, 196.6), (y1, 196.6)] {
        assert!((got - want).abs() < 1e-4, "bounds {:?}", map.bounds);
    }
    // Occluders were placed along the roads: buildings and street furniture inside every block.
    let buildings = map.obstacles.iter().filter(|o| o.class.is_none()).count();
    let furniture = map
        .obstacles
        .iter()
        .filter(|o| o.class == Some(ObjectClass::StaticObstacle))
        .count();
    assert!(buildings >= 9 * 4, "{buildings} buildings for 9 blocks");
    assert!(
        furniture >= 9 * 4,
        "{furniture} furniture items for 9 blocks"
    );
    // Same file, same occluders.
    assert_eq!(read_net(&net, None).unwrap().obstacles, map.obstacles);
}

#[test]
fn a_gzipped_network_reads_like_the_plain_one() {
    use std::io::Write;
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let gz = dir.path().join("grid.net.xml.gz");
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    enc.write_all(&std::fs::read(&net).unwrap()).unwrap();
    std::fs::write(&gz, enc.finish().unwrap()).unwrap();
    assert_eq!(read_net(&gz, None).unwrap(), read_net(&net, None).unwrap());
}

#[test]
fn polygons_and_pois_of_an_additional_file_become_occluders() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let poly = dir.path().join("city.poly.xml");
    std::fs::write(
        &poly,
        r#"<additional>
    <poly id="b1" type="building.yes" color="red" fill="1" layer="1" shape="10,10 10,30 40,30 40,10 10,10"/>
    <poly id="park" type="landuse.grass" shape="70,70 120,70 120,120"/>
    <poi id="t1" type="natural.tree" x="100" y="5" width="2"/>
    <poi id="bench" type="amenity.bench" x="101" y="5"/>
</additional>
"#,
    )
    .unwrap();
    let map = read_net(&net, Some(&poly)).unwrap();
    assert_eq!(
        map.obstacles.len(),
        2,
        "building and tree; grass and bench do not occlude"
    );
    let building = &map.obstacles[0];
    assert_eq!(building.class, None);
    // Clockwise in the file, closing point repeated: stored reversed (counter-clockwise), 4 corners.
    assert_eq!(
        building.outline,
        vec![(40.0, 10.0), (40.0, 30.0), (10.0, 30.0), (10.0, 10.0)]
    );
    let tree = &map.obstacles[1];
    assert_eq!(tree.class, Some(ObjectClass::StaticObstacle));
    // Octagon of diameter 2 m around (100, 5): first corner at angle 0.
    assert_eq!(tree.outline.len(), 8);
    assert!((tree.outline[0].0 - 101.0).abs() < 1e-5 && (tree.outline[0].1 - 5.0).abs() < 1e-5);
}

#[test]
fn a_broken_network_names_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let net = dir.path().join("bad.net.xml");
    std::fs::write(
        &net,
        "<net>\n  <edge id=\"e\">\n    <lane id=\"e_0\" index=\"0\" speed=\"fast\" length=\"10\" shape=\"0,0 10,0\"/>\n  </edge>\n</net>\n",
    )
    .unwrap();
    let err = read_net(&net, None).unwrap_err();
    assert!(matches!(err, SumoError::Xml { line: 3, .. }), "{err}");
    assert!(err.to_string().contains("bad.net.xml:3"), "{err}");
    assert!(
        err.to_string()
            .contains("<lane speed=\"fast\">: not a finite number"),
        "{err}"
    );

    let poly = dir.path().join("geo.poly.xml");
    std::fs::write(&poly, "<additional>\n<poly id=\"g\" type=\"building\" geo=\"1\" shape=\"13.4,52.5 13.5,52.5 13.5,52.6\"/>\n</additional>\n").unwrap();
    let good = dir.path().join("good.net.xml");
    std::fs::write(&good, "<net>\n<edge id=\"e\"><lane id=\"e_0\" index=\"0\" speed=\"10\" length=\"10\" shape=\"0,0 10,0\"/></edge>\n</net>\n").unwrap();
    let err = read_net(&good, Some(&poly)).unwrap_err();
    assert!(
        err.to_string().contains("geo.poly.xml:2") && err.to_string().contains("polyconvert"),
        "{err}"
    );
}

#[test]
fn coordinates_are_network_coordinates_with_the_offset_already_applied() {
    let install = sumo_common::require_sumo();
    let dir = tempfile::tempdir().unwrap();
    let net = sumo_common::grid_net(&install, dir.path());
    let shifted = dir.path().join("shifted.net.xml");
    let out = std::process::Command::new(sumo_common::tool(&install, "netconvert"))
        .arg("-s")
        .arg(&net)
        .args(["--offset.x", "100", "--offset.y", "-50", "-o"])
        .arg(&shifted)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "netconvert: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let info = civs_sim::sumo::net::read_net_info(&shifted, None).unwrap();
    // netconvert moved every coordinate by the offset and recorded it; we use the moved
    // coordinates as they are (as TraCI and FCD report them) and keep the offset.
    assert_eq!(info.net_offset, (100.0, -50.0));
    let b1 = info.map.junctions.iter().find(|j| j.id == "B1").unwrap();
    assert_eq!(b1.center, (165.0, 15.0));
    let ((x0, y0), _) = info.map.bounds;
    assert!(
        (x0 - 98.4).abs() < 1e-3 && (y0 + 51.6).abs() < 1e-3,
        "{:?}",
        info.map.bounds
    );
    // 48 normal edges, all open to every class we generate trips for.
    assert_eq!(info.edges.len(), 48);
    assert!(info
        .edges
        .iter()
        .all(|e| e.allows(civs_sim::sumo::net::TripClass::Bus)));
}
