/* libFuzzer's entry for one target of fuzz_targets.h: clang -DFUZZ_TARGET=fuzz_config ... */
#include "fuzz_targets.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    return FUZZ_TARGET(data, size);
}
