# One sample of the plant's signals. Names and order come from the signal catalog at run time,
# so no length is fixed here; values are in the catalog's engineering units.
std_msgs/Header header            # stamp = plant time of the sample
uint64 sequence                   # publisher's counter; a jump means frames were lost
string[] names
float64[] values
uint8[] quality                   # one per value, QUALITY_* below

uint8 QUALITY_GOOD = 0
uint8 QUALITY_STALE = 1           # no fresh value since the last frame (held)
uint8 QUALITY_BAD = 2             # the source itself flagged it bad
uint8 QUALITY_MISSING = 3         # never received
