//! `kanegen export fmu`: an FMI 2.0 FMU (model exchange and co-simulation)
//! built from the C of [`super::c`].
//!
//! The FMU holds `modelDescription.xml`, `binaries/PLATFORM/ID.so` (compiled
//! here with the system C compiler, `$CC` or `cc`) and its C sources in
//! `sources/`: the scene's kernel (`kg.h`, `kg.c`, prefix `kg`), the FMI 2.0
//! wrapper `fmu.c` with its co-simulation integrator (Radau IIA of order 5,
//! see the file's header), the build settings `kg_fmu_config.h` and the
//! standard FMI 2.0 headers. Nothing of kanegen is needed to run it.
//!
//! **What the export needs:** a C99 compiler that builds shared libraries
//! with `-shared -fPIC` (gcc or clang) and the C math library.
//!
//! The variables of `modelDescription.xml` are read from the compiled
//! kernel itself (a small program, `describe.c`, prints its names, start
//! values and counts), so the XML and the binary cannot disagree.

use std::ffi::OsString;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use super::c::{CFiles, c_files};
use crate::{Error, Scene, output};

/// The FMI 2.0 wrapper (model exchange and co-simulation) around a kernel
/// of prefix `kg`.
const FMU_C: &str = include_str!("fmi2/fmu.c");
/// Prints the kernel's layout for [`model_description`].
const DESCRIBE_C: &str = include_str!("fmi2/describe.c");
/// The standard FMI 2.0 headers (2-clause BSD, Modelica Association).
const HEADERS: [(&str, &str); 3] = [
    ("fmi2Functions.h", include_str!("fmi2/fmi2Functions.h")),
    (
        "fmi2FunctionTypes.h",
        include_str!("fmi2/fmi2FunctionTypes.h"),
    ),
    (
        "fmi2TypesPlatform.h",
        include_str!("fmi2/fmi2TypesPlatform.h"),
    ),
];
/// The prefix of the kernel inside the FMU (what `fmu.c` includes).
pub const PREFIX: &str = "kg";
/// The co-simulation integrator's relative tolerance when the master's
/// `fmi2SetupExperiment` gives none.
pub const DEFAULT_RTOL: f64 = 1e-10;

/// How to build an FMU: the compiler and extra flags.
#[derive(Clone, Debug, Default)]
pub struct FmuOptions {
    /// The C compiler command (split at whitespace: `"gcc -m64"` works);
    /// `None` takes `$CC`, else `cc`.
    pub cc: Option<OsString>,
    /// Flags added to every compilation (tests add `-Wall -Wextra -Werror`).
    pub extra_cflags: Vec<String>,
}

impl FmuOptions {
    /// The compiler from the environment (`$CC`, else `cc`), no extra flags.
    #[must_use]
    pub fn from_env() -> FmuOptions {
        FmuOptions {
            cc: std::env::var_os("CC").filter(|s| !s.is_empty()),
            extra_cflags: Vec::new(),
        }
    }
}

/// What the FMU is called and where its defaults come from.
#[derive(Clone, Debug)]
pub struct FmuInfo {
    /// `modelName` and `modelIdentifier` (a C identifier: the binary's name).
    pub model_identifier: String,
    /// The inputs named in the `@generated` header (scene file, model).
    pub generated_from: String,
    /// `DefaultExperiment`: stop time and output step.
    pub stop_time: f64,
    /// `DefaultExperiment` step size.
    pub step_size: f64,
    /// Absolute tolerance of the co-simulation integrator as a multiple of
    /// its relative tolerance (the scene's `atol / rtol`).
    pub atol_scale: f64,
}

impl FmuInfo {
    /// The FMU's names and defaults for a scene.
    #[must_use]
    pub fn of_scene(scene: &Scene) -> FmuInfo {
        let s = &scene.solve;
        FmuInfo {
            model_identifier: scene.ident(),
            generated_from: format!("scene {}, model {}", scene.file, scene.model),
            stop_time: s.t_end,
            step_size: s.output_every,
            atol_scale: if s.rtol > 0.0 { s.atol / s.rtol } else { 1e-2 },
        }
    }
}

/// Build the FMU of a scene at `out`, with the compiler from the
/// environment ([`FmuOptions::from_env`]).
///
/// # Errors
/// The scene's kernel cannot be emitted, no C compiler, a compiler failure
/// (its messages are shown), an unsupported platform, or `out` cannot be
/// written (nothing is left there then).
pub fn fmu(scene: &Scene, out: &Path) -> Result<(), Error> {
    fmu_with(scene, out, &FmuOptions::from_env())
}

/// [`fmu`] with explicit build options.
///
/// # Errors
/// As [`fmu`].
pub fn fmu_with(scene: &Scene, out: &Path, options: &FmuOptions) -> Result<(), Error> {
    let files = c_files(scene, PREFIX)?;
    build(&files, &FmuInfo::of_scene(scene), out, options)
}

/// The FMI 2.0 platform folder and shared-library extension of the platform
/// this is built for.
///
/// # Errors
/// A platform FMI 2.0 names no binary folder for, or one not supported here.
pub fn platform() -> Result<(&'static str, &'static str), Error> {
    if cfg!(all(target_os = "linux", target_arch = "x86_64")) {
        Ok(("linux64", "so"))
    } else if cfg!(all(target_os = "linux", target_arch = "x86")) {
        Ok(("linux32", "so"))
    } else if cfg!(target_os = "macos") {
        Ok(("darwin64", "dylib"))
    } else {
        Err(Error::new(format!(
            "export fmu: no FMI 2.0 binary folder for this platform ({} {}); supported: \
             linux64 (Linux x86_64), linux32 (Linux x86), darwin64 (macOS)",
            std::env::consts::OS,
            std::env::consts::ARCH
        )))
    }
}

/// Build an FMU from the kernel `files` (prefix `kg`) at `out`.
///
/// # Errors
/// As [`fmu`].
pub fn build(
    files: &CFiles,
    info: &FmuInfo,
    out: &Path,
    options: &FmuOptions,
) -> Result<(), Error> {
    if files.header_name != format!("{PREFIX}.h") || files.source_name != format!("{PREFIX}.c") {
        return Err(Error::new(format!(
            "export fmu: the kernel must be emitted with prefix `{PREFIX}` (got {} and {})",
            files.header_name, files.source_name
        )));
    }
    if !is_c_identifier(&info.model_identifier) {
        return Err(Error::new(format!(
            "export fmu: model identifier `{}` is not a C identifier",
            info.model_identifier
        )));
    }
    let (platform, ext) = platform()?;
    // Open the output first: an unwritable path fails before the compiler
    // runs, and on any later failure the temporary file goes away.
    let mut file = output::AtomicFile::create(out)
        .map_err(|e| Error::new(format!("{}: cannot write the FMU: {e}", out.display())))?;
    let dir = tempfile::Builder::new()
        .prefix("kanegen-fmu-")
        .tempdir()
        .map_err(|e| Error::new(format!("export fmu: cannot create a temporary folder: {e}")))?;
    let d = dir.path();
    let mut sources: Vec<(String, String)> = vec![
        (files.header_name.clone(), files.header.clone()),
        (files.source_name.clone(), files.source.clone()),
        ("fmu.c".into(), FMU_C.into()),
    ];
    for (n, t) in HEADERS {
        sources.push((n.into(), t.into()));
    }
    for (n, t) in &sources {
        write_file(&d.join(n), t)?;
    }
    write_file(&d.join("describe.c"), DESCRIBE_C)?;
    let cc = Compiler::new(options);
    // The kernel once, position-independent, for both the describer and
    // the shared library.
    cc.run(d, &["-c", "kg.c", "-o", "kg.o", "-fPIC"], "the kernel kg.c")?;
    cc.run(
        d,
        &["describe.c", "kg.o", "-o", "describe", "-lm"],
        "describe.c",
    )?;
    let layout = describe(&d.join("describe"))?;
    // The GUID hashes everything that defines the FMU except itself.
    let template = model_description(&layout, info, "{GUID}");
    let mut hash = Fnv128::new();
    hash.update(template.as_bytes());
    for (n, t) in &sources {
        hash.update(n.as_bytes());
        hash.update(t.as_bytes());
    }
    hash.update(format!("{:e}", info.atol_scale).as_bytes());
    let guid = hash.guid();
    let xml = model_description(&layout, info, &guid);
    let config = config_header(info, &guid);
    write_file(&d.join("kg_fmu_config.h"), &config)?;
    sources.push(("kg_fmu_config.h".into(), config));
    let lib = format!("{}.{ext}", info.model_identifier);
    cc.run(
        d,
        &["-shared", "-fPIC", "fmu.c", "kg.o", "-o", &lib, "-lm"],
        "the FMU wrapper fmu.c",
    )?;
    let binary = std::fs::read(d.join(&lib))
        .map_err(|e| Error::new(format!("export fmu: cannot read the built {lib}: {e}")))?;
    let zipped = zip_fmu(
        &xml,
        &format!("binaries/{platform}/{lib}"),
        &binary,
        &sources,
    )?;
    file.write_all(&zipped)
        .and_then(|()| file.commit())
        .map_err(|e| Error::new(format!("{}: cannot write the FMU: {e}", out.display())))
}

fn write_file(path: &Path, text: &str) -> Result<(), Error> {
    std::fs::write(path, text)
        .map_err(|e| Error::new(format!("export fmu: cannot write {}: {e}", path.display())))
}

fn is_c_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// The C compiler and the flags every compilation gets.
struct Compiler {
    program: OsString,
    pre: Vec<OsString>,
    flags: Vec<String>,
    /// How the user named it (`cc`, or `$CC = ...`), for messages.
    shown: String,
}

impl Compiler {
    fn new(options: &FmuOptions) -> Compiler {
        let (cmd, from_env) = match &options.cc {
            Some(c) => (c.clone(), true),
            None => ("cc".into(), false),
        };
        let text = cmd.to_string_lossy().into_owned();
        let mut words = text.split_whitespace().map(OsString::from);
        let program = words.next().unwrap_or_else(|| "cc".into());
        let pre = words.collect();
        let mut flags = vec!["-std=c99".to_string(), "-O2".to_string()];
        flags.extend(options.extra_cflags.iter().cloned());
        Compiler {
            program,
            pre,
            flags,
            shown: if from_env {
                format!("`{text}` (from CC)")
            } else {
                "`cc`".into()
            },
        }
    }

    fn run(&self, dir: &Path, args: &[&str], what: &str) -> Result<(), Error> {
        let result = Command::new(&self.program)
            .args(&self.pre)
            .args(&self.flags)
            .args(args)
            .current_dir(dir)
            .output();
        let out = match result {
            Ok(o) => o,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(Error::with_detail(
                    format!("export fmu: the C compiler {} was not found", self.shown),
                    vec![
                        "the FMU's binary is compiled from C on this machine: install a C compiler \
                         (gcc or clang) or set the variable CC to one"
                            .into(),
                    ],
                ));
            }
            Err(e) => {
                return Err(Error::new(format!(
                    "export fmu: cannot run the C compiler {}: {e} (set the variable CC to a C \
                     compiler)",
                    self.shown
                )));
            }
        };
        if out.status.success() {
            return Ok(());
        }
        let mut detail: Vec<String> = String::from_utf8_lossy(&out.stderr)
            .lines()
            .map(str::to_string)
            .collect();
        detail.extend(
            String::from_utf8_lossy(&out.stdout)
                .lines()
                .map(str::to_string),
        );
        Err(Error::with_detail(
            format!(
                "export fmu: the C compiler {} failed on {what} ({})",
                self.shown, out.status
            ),
            detail,
        ))
    }
}

/// The kernel's layout, as `describe.c` prints it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Layout {
    /// `KG_TIME_INVARIANT`.
    pub time_invariant: bool,
    /// Constants become tunable parameters (else constants).
    pub constants_tunable: bool,
    /// State names and start values (`x0`).
    pub states: Vec<(String, f64)>,
    /// Output names.
    pub outputs: Vec<String>,
    /// Constant names and the scene's values.
    pub constants: Vec<(String, f64)>,
    /// Input names.
    pub inputs: Vec<String>,
}

fn describe(program: &Path) -> Result<Layout, Error> {
    let out = Command::new(program).output().map_err(|e| {
        Error::new(format!(
            "export fmu: cannot run the kernel describer {}: {e}",
            program.display()
        ))
    })?;
    let text = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        return Err(Error::new(format!(
            "export fmu: the kernel describer failed ({})",
            out.status
        )));
    }
    parse_layout(&text)
}

/// Parse `describe.c`'s output.
///
/// # Errors
/// A malformed line (the describer and this parser disagree).
pub fn parse_layout(text: &str) -> Result<Layout, Error> {
    let bad = |line: &str| Error::new(format!("export fmu: the kernel describer printed `{line}`"));
    let mut l = Layout::default();
    let mut ended = false;
    let mut lines = text.lines();
    if lines.next() != Some("kanegen-describe 1") {
        return Err(Error::new(
            "export fmu: the kernel describer printed no header",
        ));
    }
    for line in lines {
        let (key, rest) = line.split_once(' ').unwrap_or((line, ""));
        let num_name = || -> Result<(String, f64), Error> {
            let (v, n) = rest.split_once(' ').ok_or_else(|| bad(line))?;
            let v: f64 = v.parse().map_err(|_| bad(line))?;
            Ok((n.to_string(), v))
        };
        match key {
            "time_invariant" => l.time_invariant = rest == "1",
            "constants_tunable" => l.constants_tunable = rest == "1",
            "state" => l.states.push(num_name()?),
            "constant" => l.constants.push(num_name()?),
            "output" => l.outputs.push(rest.to_string()),
            "input" => l.inputs.push(rest.to_string()),
            "end" => ended = true,
            _ => return Err(bad(line)),
        }
    }
    if !ended {
        return Err(Error::new(
            "export fmu: the kernel describer's output is cut short",
        ));
    }
    Ok(l)
}

fn xml_escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c => o.push(c),
        }
    }
    o
}

/// A real in XML: the shortest text that reads back to the same `f64`.
fn real(v: f64) -> String {
    format!("{v:?}")
}

/// `modelDescription.xml`. Value references as in `fmu.c`: states, their
/// derivatives, outputs, constants, inputs; the variables are listed in that
/// order.
#[must_use]
pub fn model_description(layout: &Layout, info: &FmuInfo, guid: &str) -> String {
    let id = xml_escape(&info.model_identifier);
    let n = layout.states.len();
    let version = env!("CARGO_PKG_VERSION");
    let mut x = String::new();
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        x,
        "<!-- @generated by kanegen {version} (kanegen export fmu) from {}; do not edit -->",
        xml_escape(&info.generated_from).replace("--", "- -")
    );
    let _ = writeln!(
        x,
        r#"<fmiModelDescription fmiVersion="2.0" modelName="{id}" guid="{guid}" description="kanegen kernel of {}" generationTool="kanegen {version}" variableNamingConvention="flat" numberOfEventIndicators="0">"#,
        xml_escape(&info.generated_from)
    );
    let sources = r#"    <SourceFiles>
      <File name="fmu.c"/>
      <File name="kg.c"/>
    </SourceFiles>"#;
    let common = r#"canNotUseMemoryManagementFunctions="false" canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false""#;
    let _ = writeln!(
        x,
        r#"  <ModelExchange modelIdentifier="{id}" needsExecutionTool="false" completedIntegratorStepNotNeeded="true" canBeInstantiatedOnlyOncePerProcess="false" {common}>
{sources}
  </ModelExchange>
  <CoSimulation modelIdentifier="{id}" needsExecutionTool="false" canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false" {common}>
{sources}
  </CoSimulation>
  <LogCategories>
    <Category name="logStatusError" description="Errors: bad arguments, calls out of order, integrator failures"/>
    <Category name="logEvents" description="Instantiation, termination and integrator statistics"/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="{}" tolerance="{}" stepSize="{}"/>
  <ModelVariables>"#,
        real(info.stop_time),
        real(DEFAULT_RTOL),
        real(info.step_size)
    );
    // A state's derivative is another state when the kernel says so by name
    // (x = [q; qdot], and qdot's names are `der(q)`): that state carries the
    // `derivative` attribute, as a Modelica tool exports a second-order
    // system. Only the others get a variable of their own, `der(NAME)`, at
    // value reference N + i (references need not be contiguous).
    let state_index: std::collections::HashMap<&str, usize> = layout
        .states
        .iter()
        .enumerate()
        .map(|(i, (name, _))| (name.as_str(), i))
        .collect();
    let derivative_state: Vec<Option<usize>> = layout
        .states
        .iter()
        .map(|(name, _)| state_index.get(format!("der({name})").as_str()).copied())
        .collect();
    let mut index = 0usize;
    let mut var = |x: &mut String,
                   name: &str,
                   vr: usize,
                   attrs: &str,
                   desc: &str,
                   real_attrs: &str| {
        let _ = writeln!(
            x,
            r#"    <ScalarVariable name="{}" valueReference="{vr}" description="{}" {attrs}><Real{real_attrs}/></ScalarVariable>"#,
            xml_escape(name),
            xml_escape(desc)
        );
        index += 1;
        index
    };
    // The variable index of each state and of each state's derivative.
    let mut state_var = vec![0usize; n];
    let mut deriv_var = vec![0usize; n];
    for (j, (name, x0)) in layout.states.iter().enumerate() {
        let of = derivative_state.iter().position(|d| *d == Some(j));
        let derivative = of.map_or(String::new(), |i| format!(r#" derivative="{}""#, i + 1));
        state_var[j] = var(
            &mut x,
            name,
            j,
            r#"causality="local" variability="continuous" initial="exact""#,
            "state",
            &format!(r#" start="{}"{derivative}"#, real(*x0)),
        );
    }
    for (i, (name, _)) in layout.states.iter().enumerate() {
        if let Some(j) = derivative_state[i] {
            deriv_var[i] = state_var[j];
            continue;
        }
        deriv_var[i] = var(
            &mut x,
            &format!("der({name})"),
            n + i,
            r#"causality="local" variability="continuous" initial="calculated""#,
            "state derivative",
            &format!(r#" derivative="{}""#, state_var[i]),
        );
    }
    let mut outputs = Vec::new();
    for (k, name) in layout.outputs.iter().enumerate() {
        outputs.push(var(
            &mut x,
            name,
            2 * n + k,
            r#"causality="output" variability="continuous" initial="calculated""#,
            "output",
            "",
        ));
    }
    let nc = layout.constants.len();
    for (k, (name, v)) in layout.constants.iter().enumerate() {
        let attrs = if layout.constants_tunable {
            r#"causality="parameter" variability="fixed" initial="exact""#
        } else {
            r#"causality="local" variability="constant" initial="exact""#
        };
        var(
            &mut x,
            name,
            2 * n + layout.outputs.len() + k,
            attrs,
            "model constant",
            &format!(r#" start="{}""#, real(*v)),
        );
    }
    for (k, name) in layout.inputs.iter().enumerate() {
        var(
            &mut x,
            name,
            2 * n + layout.outputs.len() + nc + k,
            r#"causality="input" variability="continuous""#,
            "input signal",
            r#" start="0.0""#,
        );
    }
    let _ = writeln!(x, "  </ModelVariables>\n  <ModelStructure>");
    let derivatives = deriv_var;
    let list = |x: &mut String, tag: &str, idx: &[usize]| {
        if idx.is_empty() {
            return;
        }
        let _ = writeln!(x, "    <{tag}>");
        for i in idx {
            let _ = writeln!(x, r#"      <Unknown index="{i}"/>"#);
        }
        let _ = writeln!(x, "    </{tag}>");
    };
    list(&mut x, "Outputs", &outputs);
    list(&mut x, "Derivatives", &derivatives);
    // Initial unknowns: the outputs and the derivatives that are not states
    // (initial="calculated"), in ascending index order.
    let mut initial: Vec<usize> = derivatives
        .iter()
        .copied()
        .filter(|d| !state_var.contains(d))
        .collect();
    initial.extend(&outputs);
    initial.sort_unstable();
    list(&mut x, "InitialUnknowns", &initial);
    let _ = writeln!(x, "  </ModelStructure>\n</fmiModelDescription>");
    x
}

fn config_header(info: &FmuInfo, guid: &str) -> String {
    format!(
        "/* @generated by kanegen {} (kanegen export fmu) from {}; do not edit.\n   \
         The FMU's build settings, read by fmu.c. */\n\
         #ifndef KG_FMU_CONFIG_H\n#define KG_FMU_CONFIG_H\n\
         #define KG_FMU_GUID \"{guid}\"\n\
         #define KG_FMU_MODEL_IDENTIFIER \"{}\"\n\
         /* The co-simulation integrator's relative tolerance when the master gives none. */\n\
         #define KG_FMU_DEFAULT_RTOL {:e}\n\
         /* Its absolute tolerance is this times the relative one (the scene's atol / rtol). */\n\
         #define KG_FMU_ATOL_SCALE {:e}\n\
         #endif\n",
        env!("CARGO_PKG_VERSION"),
        info.generated_from.replace("*/", "* /"),
        info.model_identifier,
        DEFAULT_RTOL,
        info.atol_scale
    )
}

fn zip_fmu(
    xml: &str,
    binary_path: &str,
    binary: &[u8],
    sources: &[(String, String)],
) -> Result<Vec<u8>, Error> {
    use zip::write::SimpleFileOptions;
    let zerr =
        |e: zip::result::ZipError| Error::new(format!("export fmu: cannot zip the FMU: {e}"));
    let ioerr = |e: std::io::Error| Error::new(format!("export fmu: cannot zip the FMU: {e}"));
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let opts = SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated)
        .unix_permissions(0o644);
    w.start_file("modelDescription.xml", opts).map_err(zerr)?;
    w.write_all(xml.as_bytes()).map_err(ioerr)?;
    w.start_file(binary_path, opts.unix_permissions(0o755))
        .map_err(zerr)?;
    w.write_all(binary).map_err(ioerr)?;
    for (n, t) in sources {
        w.start_file(format!("sources/{n}"), opts).map_err(zerr)?;
        w.write_all(t.as_bytes()).map_err(ioerr)?;
    }
    Ok(w.finish().map_err(zerr)?.into_inner())
}

/// FNV-1a, 128 bits: a stable content hash for the GUID (written here
/// because the standard library's hasher may change between Rust versions,
/// and ten lines are not worth a dependency).
struct Fnv128(u128);

impl Fnv128 {
    fn new() -> Fnv128 {
        Fnv128(0x6c62_272e_07bb_0142_62b8_2175_6295_c58d)
    }

    fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u128::from(b);
            self.0 = self
                .0
                .wrapping_mul(0x0000_0000_0100_0000_0000_0000_0000_013b);
        }
        // A separator, so that ("ab", "c") and ("a", "bc") differ.
        self.0 ^= 0xff;
        self.0 = self
            .0
            .wrapping_mul(0x0000_0000_0100_0000_0000_0000_0000_013b);
    }

    fn guid(&self) -> String {
        let h = format!("{:032x}", self.0);
        format!(
            "{{{}-{}-{}-{}-{}}}",
            &h[0..8],
            &h[8..12],
            &h[12..16],
            &h[16..20],
            &h[20..32]
        )
    }
}

/// Where [`build`] would put the binary inside the FMU, for a model
/// identifier (for tests and messages).
///
/// # Errors
/// As [`platform`].
pub fn binary_path(model_identifier: &str) -> Result<PathBuf, Error> {
    let (p, ext) = platform()?;
    Ok(PathBuf::from(format!(
        "binaries/{p}/{model_identifier}.{ext}"
    )))
}
