//! `claimnav map check | info | render | route | generate`.

use std::process::ExitCode;

use anyhow::{Context, Result};
use claimnav_map::SemanticMap;

use crate::args::{GenerateCommand, MapCommand};
use crate::{emit, emit_json};

fn load(path: &std::path::Path) -> Result<SemanticMap> {
    Ok(SemanticMap::load(path)?)
}

pub fn run(cmd: MapCommand) -> Result<ExitCode> {
    match cmd {
        MapCommand::Check { file } => {
            let m = load(&file)?;
            let subs = m.areas.iter().filter(|a| a.parent.is_some()).count();
            emit(&format!(
                "{}: ok — map \"{}\": {} areas ({} sub-areas, {} stations), {} interfaces, {} boundaries, {} objectives, {} events",
                file.display(),
                m.name,
                m.areas.len(),
                subs,
                m.stations().len(),
                m.interfaces.len(),
                m.boundaries.len(),
                m.objectives.len(),
                m.events.len()
            ))?;
        }
        MapCommand::Info { file, json } => {
            let m = load(&file)?;
            let name = |a: claimnav_map::AreaId| m.area(a).name.clone();
            let rows: Vec<serde_json::Value> = m
                .areas
                .iter()
                .map(|a| {
                    serde_json::json!({
                        "id": a.name,
                        "kind": kind(a),
                        "station": a.station,
                        "wait_allowed": a.wait_allowed,
                        "single_robot": a.single_robot,
                        "speed_limit_mps": a.speed_limit_mps,
                        "parent": a.parent.map(name),
                        "sub_areas": a.children.iter().map(|c| name(*c)).collect::<Vec<_>>(),
                        "line": a.line,
                    })
                })
                .collect();
            if json {
                emit_json(serde_json::json!({
                    "map": file.display().to_string(),
                    "name": m.name,
                    "areas": rows,
                }))?;
            } else {
                let mut out = format!(
                    "{}: map \"{}\", {} areas\n{:<10} {:<10} {:<8} {:<10} {}",
                    file.display(),
                    m.name,
                    m.areas.len(),
                    "id",
                    "kind",
                    "station",
                    "within",
                    "sub-areas"
                );
                for a in &m.areas {
                    out.push_str(&format!(
                        "\n{:<10} {:<10} {:<8} {:<10} {}",
                        a.name,
                        kind(a),
                        if a.station { "yes" } else { "" },
                        a.parent.map(name).unwrap_or_default(),
                        a.children
                            .iter()
                            .map(|c| name(*c))
                            .collect::<Vec<_>>()
                            .join(" ")
                    ));
                }
                emit(&out)?;
            }
        }
        MapCommand::Render { file, output } => {
            let m = load(&file)?;
            std::fs::write(&output, claimnav_map::svg::render_map(&m))
                .with_context(|| format!("writing {}", output.display()))?;
            emit(&format!("wrote {}", output.display()))?;
        }
        MapCommand::Route { file, from, to } => {
            let m = load(&file)?;
            let id = |n: &str| {
                m.area_by_name(n).with_context(|| {
                    format!(
                        "{}: no area \"{n}\" (`claimnav map info {}` lists them)",
                        file.display(),
                        file.display()
                    )
                })
            };
            let r = m.route(id(&from)?, id(&to)?)?;
            let names: Vec<&str> = r.areas.iter().map(|a| m.area(*a).name.as_str()).collect();
            emit(&format!("{} ({:.2} m)", names.join(" → "), r.length_m))?;
        }
        MapCommand::Generate(GenerateCommand::Warehouse {
            aisles,
            aisle_length_m,
            stations_per_aisle_end,
            two_lane,
            output,
        }) => {
            let w = claimnav_map::generate::Warehouse {
                aisles,
                aisle_length_m,
                stations_per_aisle_end,
                two_lane,
            };
            let text = w.toml()?;
            // The generator's own output must pass the loader: a failure here is our bug, said
            // before anything is written.
            let m = SemanticMap::from_toml_str(&text, "generated map")?;
            match output {
                Some(path) => {
                    std::fs::write(&path, &text)
                        .with_context(|| format!("writing {}", path.display()))?;
                    emit(&format!(
                        "wrote {}: map \"{}\", {} areas, {} stations, {} interfaces, {} boundaries",
                        path.display(),
                        m.name,
                        m.areas.len(),
                        m.stations().len(),
                        m.interfaces.len(),
                        m.boundaries.len()
                    ))?;
                }
                None => emit(text.trim_end())?,
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// What an area is, in one word: a station, a junction (no waiting), a single-robot zone, a
/// lane (a one-way sub-area), a corridor (it has sub-areas), or a plain area.
fn kind(a: &claimnav_map::Area) -> &'static str {
    if a.station {
        "station"
    } else if a.single_robot {
        "zone"
    } else if a.one_way.is_some() {
        "lane"
    } else if !a.children.is_empty() {
        "corridor"
    } else if !a.wait_allowed {
        "junction"
    } else {
        "area"
    }
}
