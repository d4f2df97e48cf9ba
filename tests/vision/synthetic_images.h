// Synthetic images shared by the vision tests: a printed texture and Gaussian sensor noise, both seeded.
#pragma once

#include <algorithm>
#include <cstdint>
#include <random>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace skill::testing {

// Random rectangles, discs and strokes on a coloured ground: a part with printed or moulded detail.
inline cv::Mat Texture(cv::Size size, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> level(0, 255);
  cv::Mat t(size, CV_8UC3, cv::Scalar(level(rng), level(rng), level(rng)));
  std::uniform_int_distribution<int> x(0, size.width - 1);
  std::uniform_int_distribution<int> y(0, size.height - 1);
  std::uniform_int_distribution<int> extent(2, std::max(3, std::min(size.width, size.height) / 5));
  for (int i = 0; i < size.area() / 50; ++i) {
    const cv::Scalar colour(level(rng), level(rng), level(rng));
    switch (i % 3) {
      case 0: cv::rectangle(t, cv::Rect(x(rng), y(rng), extent(rng), extent(rng)), colour, cv::FILLED, cv::LINE_AA); break;
      case 1: cv::circle(t, {x(rng), y(rng)}, extent(rng) / 2 + 1, colour, cv::FILLED, cv::LINE_AA); break;
      default: cv::line(t, {x(rng), y(rng)}, {x(rng), y(rng)}, colour, 1 + i % 2, cv::LINE_AA); break;
    }
  }
  cv::GaussianBlur(t, t, cv::Size(0, 0), 0.7);
  return t;
}

// Adds zero-mean Gaussian noise of `sigma` grey levels to an 8-bit 3-channel image, saturating.
inline void AddNoise(cv::Mat& image, std::uint64_t seed, double sigma) {
  cv::RNG rng(seed);
  cv::Mat noise(image.size(), CV_16SC3);
  rng.fill(noise, cv::RNG::NORMAL, 0.0, sigma);
  cv::Mat wide;
  image.convertTo(wide, CV_16SC3);
  wide += noise;
  wide.convertTo(image, CV_8UC3);
}

}  // namespace skill::testing
