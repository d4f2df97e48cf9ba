#include <gtest/gtest.h>
TEST(Placeholderlearning, Builds) { SUCCEED(); }
