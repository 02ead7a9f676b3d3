//! RheoML, the XML data-exchange layout TA TRIOS writes (docs/experiments-files.md
//! "RheoML"), read with `roxmltree` (a maintained XML parser; DTDs refused, so no entity
//! expansion): the root `RheoML_Dataset`, metadata elements (`Source` with `RawDataFile`,
//! `Date`, `Time`; `Sample` with `SampleName`; …) and one `ExperimentalData` element per
//! step or segment (attributes `DataType`, `SegmentNumber`, …), each holding one element per
//! measured point (`<RVM>`, `<DMA>`, …) whose children are the values, named by their tag
//! with the unit in a `unit` attribute: `<ShearRate unit="1/s">0.5</ShearRate>`.
//!
//! Each `ExperimentalData` is a block: its columns are the point fields in order of first
//! appearance, its rows the points, each on the line its element starts; a field a point
//! lacks is an empty cell. A document with no point (the layout of a table) is refused as
//! holding no data.

use roxmltree::{Document, Node, ParsingOptions};

use super::structured::{Builder, Cell};
use super::table::{Format, Table, UnitSource};
use super::{DataError, DataErrorKind, Rejected};

/// The root element of a RheoML document.
const ROOT: &str = "RheoML_Dataset";

/// The element of one step's (segment's) data.
const DATA: &str = "ExperimentalData";

/// Attributes that name a step, in the order looked for.
const NAME_ATTRIBUTES: [&str; 3] = ["Name", "StepName", "name"];

/// Is this XML text RheoML? Its root element is `RheoML_Dataset` (looked for in the text
/// before parsing: a RheoCompass layout or any other XML goes to its own message).
pub(super) fn is_rheoml(text: &str) -> bool {
    root_name(text).is_some_and(|n| n.rsplit(':').next() == Some(ROOT))
}

/// The name of the first element: past the declaration, comments and processing
/// instructions.
fn root_name(text: &str) -> Option<&str> {
    let mut rest = text.trim_start_matches('\u{feff}');
    loop {
        rest = rest.trim_start();
        if let Some(r) = rest.strip_prefix("<?") {
            rest = &r[r.find("?>")? + 2..];
        } else if let Some(r) = rest.strip_prefix("<!--") {
            rest = &r[r.find("-->")? + 3..];
        } else if let Some(r) = rest.strip_prefix("<!") {
            // A document type, with its internal subset in brackets if it has one.
            let close = match (r.find('['), r.find('>')) {
                (Some(b), Some(g)) if b < g => r.find("]>")? + 1,
                (_, g) => g?,
            };
            rest = &r[close + 1..];
        } else {
            let r = rest.strip_prefix('<')?;
            let end = r.find(|c: char| c.is_whitespace() || c == '>' || c == '/')?;
            return Some(&r[..end]);
        }
    }
}

/// Read a RheoML document into one block per `ExperimentalData`.
pub(super) fn read(text: &str, max_rows: usize) -> Result<Table, Rejected> {
    let options = ParsingOptions {
        allow_dtd: false,
        ..ParsingOptions::default()
    };
    let doc = Document::parse_with_options(text, options).map_err(|e| {
        let pos = e.pos();
        Rejected::from(
            DataError::new(DataErrorKind::Syntax, format!("RheoML: {e}"))
                .at(pos.row as usize, Some(pos.col as usize)),
        )
    })?;
    let line_of = |n: Node| doc.text_pos_at(n.range().start).row as usize;
    let root = doc.root_element();
    let mut meta = Vec::new();
    for child in root.children().filter(|n| n.is_element()) {
        if child.tag_name().name() != DATA {
            leaves(child, child.tag_name().name().to_string(), &mut meta);
        }
    }
    let mut b = Builder::new(Format::Rheoml, max_rows);
    let mut steps = 0;
    for data in root
        .children()
        .filter(|n| n.is_element() && n.tag_name().name() == DATA)
    {
        steps += 1;
        let points: Vec<Node> = data
            .children()
            .filter(|n| n.is_element() && n.children().any(|c| c.is_element()))
            .collect();
        // The columns: each point field (tag, unit) in order of first appearance.
        let mut columns: Vec<(String, String)> = Vec::new();
        for p in &points {
            for f in p.children().filter(|n| n.is_element()) {
                let c = (f.tag_name().name().to_string(), unit(f));
                if !columns.contains(&c) {
                    columns.push(c);
                }
            }
        }
        let mut block_meta = meta.clone();
        block_meta.extend(
            data.attributes()
                .map(|a| (a.name().to_string(), a.value().to_string())),
        );
        for leaf in data
            .children()
            .filter(|n| n.is_element() && !n.children().any(|c| c.is_element()))
        {
            let v = leaf.text().unwrap_or("").trim().to_string();
            block_meta.push((leaf.tag_name().name().to_string(), v));
        }
        b.block(
            Some(step_name(data, steps)),
            line_of(data),
            block_meta,
            &columns,
            UnitSource::Attribute,
        );
        for (k, p) in points.iter().enumerate() {
            let line = line_of(*p);
            let cells = columns
                .iter()
                .map(|(tag, u)| {
                    let field = p
                        .children()
                        .find(|f| f.is_element() && f.tag_name().name() == tag && unit(*f) == *u);
                    cell(k, p.tag_name().name(), tag, field)
                })
                .collect();
            b.row(line, cells)?;
        }
    }
    b.finish(|| {
        let what = if steps == 0 {
            format!("no {DATA} element")
        } else {
            format!("{steps} {DATA} element(s) without a measured point")
        };
        DataError::new(
            DataErrorKind::Empty,
            format!("no table: a RheoML document with {what}: it holds no measured values"),
        )
        .at(line_of(root), Some(1))
        .field("file")
    })
}

/// The unit of a value element (its `unit` attribute, any case), empty for none.
fn unit(n: Node) -> String {
    n.attributes()
        .find(|a| a.name().eq_ignore_ascii_case("unit") || a.name().eq_ignore_ascii_case("units"))
        .map_or(String::new(), |a| a.value().trim().to_string())
}

/// The step's name as written: a name attribute, else its data type and segment
/// (`RVM, segment 2`), else its place.
fn step_name(data: Node, k: usize) -> String {
    if let Some(n) = NAME_ATTRIBUTES.iter().find_map(|a| data.attribute(*a)) {
        return n.to_string();
    }
    match (data.attribute("DataType"), data.attribute("SegmentNumber")) {
        (Some(t), Some(s)) => format!("{t}, segment {s}"),
        (None, Some(s)) => format!("segment {s}"),
        (Some(t), None) => format!("{t} {k}"),
        (None, None) => format!("{DATA} {k}"),
    }
}

/// The metadata of an element's leaves, keyed by their path (`Source/RawDataFile`).
fn leaves(n: Node, path: String, out: &mut Vec<(String, String)>) {
    let children: Vec<Node> = n.children().filter(|c| c.is_element()).collect();
    if children.is_empty() {
        out.push((path, n.text().unwrap_or("").trim().to_string()));
        return;
    }
    for c in children {
        leaves(c, format!("{path}/{}", c.tag_name().name()), out);
    }
}

/// Point `k`'s value of field `tag` (`None`: the point lacks it).
fn cell(k: usize, point: &str, tag: &str, field: Option<Node>) -> Cell {
    let place = format!("{point} {}, <{tag}>", k + 1);
    let written = field
        .and_then(|f| f.text())
        .unwrap_or("")
        .trim()
        .to_string();
    if written.is_empty() {
        return Cell::Bad {
            written,
            message: format!("{place}: no value"),
        };
    }
    match written.parse::<f64>() {
        Ok(v) if v.is_finite() => Cell::Number(v, written),
        Ok(_) => Cell::Bad {
            message: format!("{place}: {written:?} is not a finite number"),
            written,
        },
        Err(_) => Cell::Bad {
            message: format!("{place}: {written:?} is not a number"),
            written,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = "\u{feff}<?xml version=\"1.0\" encoding=\"utf-8\"?>
<!-- exported -->
<RheoML_Dataset>
  <Source><RawDataFile>C:\\data\\run.tri</RawDataFile><Date>2026-12-01</Date></Source>
  <ExperimentalData DataType=\"RVM\" SegmentNumber=\"1\">
    <RVM><Time unit=\"s\">0.5</Time><ShearRate unit=\"1/s\">0.5</ShearRate></RVM>
    <RVM><Time unit=\"s\">1.0</Time><ShearRate unit=\"1/s\">0.5</ShearRate></RVM>
  </ExperimentalData>
  <ExperimentalData DataType=\"DMA\" SegmentNumber=\"2\">
    <DMA><Frequency unit=\"Hz\">1</Frequency><Status>ok</Status></DMA>
  </ExperimentalData>
</RheoML_Dataset>
";

    #[test]
    fn each_segment_is_a_block_with_its_fields_and_units() {
        assert!(is_rheoml(DOC));
        assert!(!is_rheoml("<?xml version=\"1.0\"?><Export Version=\"1\"/>"));
        let t = read(DOC, 100).unwrap();
        assert_eq!(t.format, Format::Rheoml);
        assert_eq!(t.blocks.len(), 2);
        assert_eq!(t.blocks[0].name.as_deref(), Some("RVM, segment 1"));
        assert_eq!(t.blocks[1].name.as_deref(), Some("DMA, segment 2"));
        assert_eq!(t.blocks[0].line, 5);
        assert_eq!(
            (t.rows.get(1).line, t.rows.get(1).values[..2].to_vec()),
            (7, vec![1.0, 0.5])
        );
        let c: Vec<(&str, &str)> = t
            .columns
            .iter()
            .map(|c| (c.name.as_str(), c.unit.as_str()))
            .collect();
        assert_eq!(
            c,
            [
                ("Time", "s"),
                ("ShearRate", "1/s"),
                ("Frequency", "Hz"),
                ("Status", "")
            ]
        );
        assert!(t.blocks[0].meta.contains(&(
            "Source/RawDataFile".to_string(),
            "C:\\data\\run.tri".to_string()
        )));
        assert_eq!(t.bad_counts[3], 1);
    }

    #[test]
    fn a_broken_or_empty_document_is_refused_with_its_place() {
        let e = read(
            "<RheoML_Dataset>\n<ExperimentalData>\n</RheoML_Dataset>",
            10,
        )
        .unwrap_err();
        assert_eq!(
            (e.errors[0].kind, e.errors[0].line),
            (DataErrorKind::Syntax, Some(3))
        );
        let e = read(
            "<RheoML_Dataset>\n<Source><Date>1</Date></Source>\n</RheoML_Dataset>",
            10,
        )
        .unwrap_err();
        assert_eq!(e.errors[0].kind, DataErrorKind::Empty);
        assert!(e.errors[0].message.contains("no ExperimentalData"), "{e:?}");
        let dtd = "<!DOCTYPE RheoML_Dataset [<!ENTITY a \"b\">]><RheoML_Dataset/>";
        assert!(is_rheoml(dtd));
        assert_eq!(
            read(dtd, 10).unwrap_err().errors[0].kind,
            DataErrorKind::Syntax
        );
    }
}
