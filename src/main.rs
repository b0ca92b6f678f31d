fn main() {
    println!("sinfonia: under construction");
}
