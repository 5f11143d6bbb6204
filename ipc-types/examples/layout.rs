fn main() {
    print!("{}", ipc_types::layout_markdown());
}
