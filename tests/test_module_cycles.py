"""No circles between the files of the Rust crates (tests/rust_module_cycles.py): each file imports
only from files below it, so that the layering reads one way. The checker itself is tested on
small made-up crates: it must find a circle where there is one, and only there."""

from pathlib import Path

import pytest

from rust_module_cycles import check

RUST = Path(__file__).resolve().parent.parent / "rust"
CRATES = sorted(d / "src" for d in RUST.iterdir() if (d / "src" / "lib.rs").is_file())


def test_the_crates_are_found():
    assert {c.parent.name for c in CRATES} >= {"core", "py", "server"}


@pytest.mark.parametrize("src", CRATES, ids=lambda p: p.parent.name)
def test_no_circle_between_the_files_of_a_crate(src):
    assert check(src) == []


def _crate(tmp_path, files):
    for name, text in files.items():
        f = tmp_path / name
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    return tmp_path


def test_a_circle_through_use_declarations_is_found(tmp_path):
    src = _crate(
        tmp_path,
        {
            "lib.rs": "pub mod a;\npub mod b;\n",
            "a.rs": "use crate::b::B;\npub struct A;\nfn f(_: B) {}\n",
            "b.rs": "use super::a::{self, A};\npub struct B(pub A);\n",
        },
    )
    assert check(src) == ["a.rs -> b.rs -> a.rs"]


def test_a_circle_through_a_path_in_code_or_a_test_module_is_found(tmp_path):
    src = _crate(
        tmp_path,
        {
            "lib.rs": "pub mod w;\n",
            "w/mod.rs": "pub mod low;\npub mod high;\n",
            "w/low.rs": (
                "pub struct Low;\n"
                "#[cfg(test)]\nmod tests {\n    #[test]\n"
                "    fn t() { let _ = crate::w::high::High::new(); }\n}\n"
            ),
            "w/high.rs": "use super::low::Low;\npub struct High(Low);\n",
        },
    )
    assert check(src) == ["w/high.rs -> w/low.rs -> w/high.rs"]


def test_re_exports_comments_and_strings_make_no_circle(tmp_path):
    # The parent re-exports its children's items, and a child imports a sibling's through the
    # parent: the dependency is child → sibling, not a circle through the parent. Names in
    # comments and strings are not imports.
    src = _crate(
        tmp_path,
        {
            "lib.rs": "pub mod f;\npub use f::{Low, High};\n",
            "f/mod.rs": "mod low;\nmod high;\npub use low::Low;\npub use high::High;\n",
            "f/low.rs": (
                "/// See [`crate::f::high::High`].\npub struct Low;\n"
                'pub const S: &str = "crate::f::High";\n'
            ),
            "f/high.rs": "use super::Low;\npub struct High(Low);\n",
        },
    )
    assert check(src) == []
    # ... and once the lower file names the higher one in code, there is one.
    (src / "f/low.rs").write_text("pub struct Low;\nfn g(_: crate::High) {}\n")
    assert check(src) == ["f/high.rs -> f/low.rs -> f/high.rs"]
