# expect: <root> | file is empty
# nothing but comments here
