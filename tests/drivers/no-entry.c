/* A shared object that is not a fesla driver at all. */
__attribute__((visibility("default"))) int not_a_driver(void) { return 42; }
