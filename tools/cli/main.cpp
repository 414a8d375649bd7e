#include <cstdio>
int main() { std::puts("mneu"); return 0; }
