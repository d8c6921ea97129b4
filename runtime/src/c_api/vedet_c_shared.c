/* libvedet.so: the C API's definitions come from the int8 runtime (vedet_c.cc, linked in whole);
 * this file only checks that the public header compiles as C. */
#include "vedet/c/vedet_c.h"
