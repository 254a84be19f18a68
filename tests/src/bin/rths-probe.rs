//! `rths` with the tests' own node kind and plant backend registered
//! ([`rths_tests::probe`]): the one line a build adds per kind or backend.

fn main() {
    rths_cli::main_with(
        rths_nodes::registry()
            .with_kind(&rths_tests::probe::SCALE)
            .with_backend(&rths_tests::probe::SPRING),
    );
}
