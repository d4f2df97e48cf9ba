#include <gtest/gtest.h>
TEST(Placeholderclient, Builds) { SUCCEED(); }
