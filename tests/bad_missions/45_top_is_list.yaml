# expect: 2 <top>
- name: x
- controller: dq
