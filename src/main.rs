fn main() {
    eprintln!("skind: the daemon arrives with the runtime issue");
    std::process::exit(2);
}
