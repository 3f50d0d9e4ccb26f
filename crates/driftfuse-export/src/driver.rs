//! A small stdin/stdout driver program for an exported file: what the tests compile, and a quick
//! way to check an export on the target.
//!
//! Each input line holds numbers separated by white space (`nan` allowed). Without arguments a
//! line is one feature row and the driver prints the prediction; with the argument `stream` a
//! line is one grid bin of signal values and it prints the features and ` | ` and the
//! prediction, or `undef`. C prints `%.17g`, Rust `{:e}`: both parse back exactly.

/// The C driver for the file exported for row identifier `id` (it `#include`s `model.c`);
/// `stream` when the export has the feature state machine.
pub fn c_driver(id: &str, stream: bool) -> String {
    let mut s = String::from(
        "#include <stdio.h>\n#include <stdlib.h>\n#include <string.h>\n#include \"model.c\"\n\
         int main(int argc, char **argv)\n{\n    static char line[1 << 16];\n    double v[256];\n\
         int stream = argc > 1 && strcmp(argv[1], \"stream\") == 0;\n",
    );
    if stream {
        s.push_str(&format!(
            "    static driftfuse_{id}_state st;\n    driftfuse_{id}_init(&st);\n"
        ));
    }
    s.push_str(
        "    while (fgets(line, sizeof line, stdin)) {\n        int n = 0;\n        char *p = line, *end;\n\
         for (;;) {\n            double d = strtod(p, &end);\n            if (end == p || n == 256)\n                break;\n\
         v[n++] = d;\n            p = end;\n        }\n",
    );
    if stream {
        s.push_str(&format!(
            "        if (stream) {{\n            double x[DRIFTFUSE_{up}_N_FEATURES];\n            int j;\n\
             if (!driftfuse_{id}_update(&st, v, x)) {{\n                puts(\"undef\");\n                continue;\n            }}\n\
             for (j = 0; j < DRIFTFUSE_{up}_N_FEATURES; j++)\n                printf(\"%.17g \", x[j]);\n\
             printf(\"| %.17g\\n\", driftfuse_predict_{id}(x));\n            continue;\n        }}\n",
            up = id.to_ascii_uppercase()
        ));
    }
    s.push_str(&format!(
        "        (void)n;\n        printf(\"%.17g\\n\", driftfuse_predict_{id}(v));\n    }}\n    (void)stream;\n    return 0;\n}}\n"
    ));
    s
}

/// The Rust driver (`#[path = "model.rs"] mod model;`); `stream` as for [`c_driver`].
pub fn rust_driver(stream: bool) -> String {
    let mut s = String::from(
        "#[path = \"model.rs\"]\nmod model;\nuse std::io::BufRead;\nfn main() {\n    \
         let stream = std::env::args().nth(1).as_deref() == Some(\"stream\");\n",
    );
    if stream {
        s.push_str("    let mut st = model::FeatureState::new();\n");
    }
    s.push_str(
        "    for line in std::io::stdin().lock().lines() {\n        let line = line.unwrap();\n        \
         let v: Vec<f64> = line.split_whitespace().map(|t| t.parse().unwrap()).collect();\n",
    );
    if stream {
        s.push_str(
            "        if stream {\n            let s: [f64; model::N_SIGNALS] = v.try_into().unwrap();\n            \
             match st.update(&s) {\n                None => println!(\"undef\"),\n                Some(x) => {\n                    \
             let f: Vec<String> = x.iter().map(|v| format!(\"{v:e}\")).collect();\n                    \
             println!(\"{} | {:e}\", f.join(\" \"), model::predict(&x));\n                }\n            }\n            continue;\n        }\n",
        );
    }
    s.push_str(
        "        let x: [f64; model::N_FEATURES] = v.try_into().unwrap();\n        println!(\"{:e}\", model::predict(&x));\n    }\n    let _ = stream;\n}\n",
    );
    s
}
