# One entry of a class map: an integer id and its name (65535: UNLABELED).
uint16 class_id
string class_name
