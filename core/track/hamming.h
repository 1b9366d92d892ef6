// Hamming distances of 256-bit binary descriptors (ORB), and exact brute-force 2-nearest-
// neighbour search for the tracker's global matching.
//
// Written here rather than with OpenCV: on tissue the descriptors cluster, so FLANN's LSH
// buckets grow large and a 1000 × 7000 search took 60–100 ms; cv::BFMatcher of Debian's
// generic x86-64 build took 70 ms. With the CPU's popcount instruction (selected at run time;
// a table fallback otherwise) and both cores the exact search takes a few milliseconds.
#pragma once

#include <cstdint>

namespace resectar::track {

// Distance of two 32-byte descriptors [bits].
int Hamming256(const std::uint8_t* a, const std::uint8_t* b);

struct Knn2 {
  int best = -1;          // index of the nearest database descriptor (−1: empty database)
  int best_distance = 257, second_distance = 257;  // [bits]; 257 where there is none
};

// For each of the nq query descriptors (rows of 32 bytes), the nearest and second-nearest of
// the ndb database descriptors. Runs on the OpenCV thread pool.
//
// With `place` (ndb ids; rows of one id are views of one 3D place), the second-nearest is the
// nearest row of another place than the best's: a place seen in several keyframes holds near-
// identical descriptors, which would otherwise fail the ratio test against each other.
void HammingKnn2(const std::uint8_t* queries, int nq, const std::uint8_t* database, int ndb, Knn2* out,
                 const int* place = nullptr);

}  // namespace resectar::track
