#include <doctest/doctest.h>

#include "cli_util.hpp"

namespace test_cli_basics {  // each test file in its own namespace: the suites are unity builds

TEST_CASE("mneu --help lists the subcommands and global options with defaults") {
  auto r = run_cli("--help");
  CHECK(r.status == 0);
  CHECK(r.out.find("--threads") != std::string::npos);
  CHECK(r.out.find("--seed") != std::string::npos);
  CHECK(r.out.find("gradcheck") != std::string::npos);
  CHECK(r.out.find("bench") != std::string::npos);
}

TEST_CASE("a subcommand's --help shows its options with defaults") {
  auto r = run_cli("gradcheck --help");
  CHECK(r.status == 0);
  CHECK(r.out.find("--eps") != std::string::npos);
  CHECK(r.out.find("1e-06") != std::string::npos);
}

TEST_CASE("bad usage exits with status 2") {
  CHECK(run_cli("").status == 2);
  CHECK(run_cli("no-such-command").status == 2);
  CHECK(run_cli("gradcheck --no-such-option").status == 2);
  CHECK(run_cli("gradcheck --threads -3").status == 2);
  auto r = run_cli("gradcheck --op no_such_op");
  CHECK(r.status == 2);
  CHECK(r.out.find("no op named") != std::string::npos);
}

TEST_CASE("mneu gradcheck passes every op and prints one row per check") {
  auto r = run_cli("gradcheck --threads 2");
  CHECK(r.status == 0);
  CHECK(r.out.find("FAIL") == std::string::npos);
  CHECK(r.out.find("softplus/beta100") != std::string::npos);
  CHECK(r.out.find("0 failed") != std::string::npos);
}

TEST_CASE("mneu gradcheck --op runs one op family") {
  auto r = run_cli("gradcheck --op matmul");
  CHECK(r.status == 0);
  CHECK(r.out.find("matmul/NT") != std::string::npos);
  CHECK(r.out.find("softplus") == std::string::npos);
}

}  // namespace test_cli_basics
